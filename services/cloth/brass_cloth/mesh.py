"""Two-sided article meshes and the manifold checks every mesh input goes through.

Section 3.3.1 of the source: the planar mesh "is then converted into a full two-sided 3D
mesh". The front layer is the planar mesh; the back layer is a mirrored copy of its
interior points; both layers share the outline points, so the result is a closed
(watertight, edge-manifold, consistently oriented) mesh whose layers coincide at rest.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from .errors import ClothInputError
from .mesher import PlanarMesh


@dataclass(frozen=True)
class ClothMesh:
    """Rest vertices (N×3), faces (F×3) and, per vertex, whether it lies on the rim (the
    outline where front and back layers meet)."""

    vertices: np.ndarray
    faces: np.ndarray
    rim: np.ndarray

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)


def two_sided(planar: PlanarMesh) -> tuple[ClothMesh, np.ndarray]:
    """The closed two-sided mesh of a planar mesh, and for each planar point its front
    vertex index (equal to the planar index: the front layer keeps the numbering)."""
    n, nb = len(planar.points), planar.n_boundary
    back = np.arange(n)
    back[nb:] = n + np.arange(n - nb)
    vertices = np.zeros((n + n - nb, 3))
    vertices[:n, :2] = planar.points
    vertices[n:, :2] = planar.points[nb:]
    back_faces = back[planar.triangles][:, [0, 2, 1]]
    faces = np.vstack([planar.triangles, back_faces])
    rim = np.zeros(len(vertices), dtype=bool)
    rim[:nb] = True
    mesh = ClothMesh(vertices, faces.astype(np.int64), rim)
    check_manifold(mesh.vertices, mesh.faces, "mesh", require_closed=True)
    return mesh, np.arange(n)


def check_manifold(vertices: np.ndarray, faces: np.ndarray, where: str,
                   require_closed: bool = False) -> None:
    """Raise ClothInputError unless the mesh is a consistently oriented 2-manifold (with
    boundary unless ``require_closed``) whose faces are non-degenerate and all connected."""
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ClothInputError(f"input {where!r}: expected F×3 triangle faces, got shape "
                              f"{faces.shape}")
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.isfinite(vertices).all():
        raise ClothInputError(f"input {where!r}: vertices must be a finite N×3 array")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ClothInputError(f"input {where!r}: face indices must lie in [0, {len(vertices)})")
    if (np.diff(np.sort(faces, axis=1), axis=1) == 0).any():
        bad = int(np.flatnonzero((np.diff(np.sort(faces, axis=1), axis=1) == 0).any(1))[0])
        raise ClothInputError(f"input {where!r}: face {bad} repeats a vertex")
    p = vertices[faces]
    area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    if (area2 <= 1e-12).any():
        raise ClothInputError(f"input {where!r}: face {int(np.argmax(area2 <= 1e-12))} has zero"
                              " area")
    _check_edges(faces, where, require_closed)
    _check_vertex_fans(faces, len(vertices), where)
    unused = np.setdiff1d(np.arange(len(vertices)), faces)
    if len(unused):
        raise ClothInputError(f"input {where!r}: vertex {int(unused[0])} belongs to no face")
    if len(connected_components(faces, len(vertices))) != 1:
        raise ClothInputError(f"input {where!r}: the mesh has several connected pieces; "
                              "simulate each article separately")


def _check_edges(faces: np.ndarray, where: str, require_closed: bool) -> None:
    directed: dict[tuple[int, int], int] = {}
    for f, (a, b, c) in enumerate(faces.tolist()):
        for edge in ((a, b), (b, c), (c, a)):
            if edge in directed:
                raise ClothInputError(
                    f"input {where!r}: edge {edge} is used twice in the same direction (faces "
                    f"{directed[edge]} and {f}): the mesh is not a consistently oriented "
                    "manifold")
            directed[edge] = f
    count: dict[tuple[int, int], int] = defaultdict(int)
    for a, b in directed:
        count[(min(a, b), max(a, b))] += 1
    if require_closed:
        open_edges = [e for e, k in count.items() if k != 2]
        if open_edges:
            raise ClothInputError(f"input {where!r}: edge {open_edges[0]} belongs to one face; "
                                  "a closed mesh is required")


def _check_vertex_fans(faces: np.ndarray, n: int, where: str) -> None:
    """Each vertex's incident faces must form one fan (a disc or half-disc), otherwise two
    sheets touch at that vertex (a non-manifold vertex)."""
    around: dict[int, list[tuple[int, int]]] = defaultdict(list)
    for a, b, c in faces.tolist():
        around[a].append((b, c))
        around[b].append((c, a))
        around[c].append((a, b))
    for vertex, links in around.items():
        succ = dict(links)
        start = next((u for u, _ in links if u not in {w for _, w in links}), links[0][0])
        seen, current = 0, start
        while current in succ and seen <= len(links):
            current = succ[current]
            seen += 1
            if current == start:
                break
        if seen != len(links):
            raise ClothInputError(f"input {where!r}: vertex {vertex} joins several sheets of "
                                  "faces (a non-manifold vertex)")


def connected_components(faces: np.ndarray, n: int) -> list[np.ndarray]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as components

    rows = faces[:, [0, 1, 2]].ravel()
    cols = faces[:, [1, 2, 0]].ravel()
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    count, labels = components(graph, directed=False)
    return [np.flatnonzero(labels == k) for k in range(count)]


def edges_of(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges (E×2)."""
    e = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)
