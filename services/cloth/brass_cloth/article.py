"""Articles: a clothing type and three dimensions turned into the two-sided mesh the
simulator uses, with its landmarks and desired configurations (sections 3.1 and 3.3.1 of the
source).

The source's meshes have "approximately 300 triangle elements" and triangles of at most
15 cm². For adult garments both cannot hold (a t-shirt is ~0.35 m² a side), so the area
bound is 15 cm² or the outline area / 75, whichever is larger: about 300 triangles for every
article, which is what the solver speed depends on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import potpourri3d as pp3d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .errors import ClothInputError
from .mesh import ClothMesh, edges_of, two_sided
from .mesher import triangulate_outline
from .outlines import ClothingType, garment_outline, polygon_area

PAPER_MAX_AREA = 15e-4


@dataclass(frozen=True)
class ArticleSpec:
    """What a user measures: a name, the clothing type and three dimensions (metres)."""

    name: str
    clothing_type: ClothingType
    dimensions: tuple[float, float, float]
    max_area: float | None = None


@dataclass(frozen=True)
class Article:
    spec: ArticleSpec
    mesh: ClothMesh
    landmarks: dict[str, int]
    configurations: dict[str, tuple[int, int]]
    default_configuration: str
    geodesics: np.ndarray = field(repr=False)

    @property
    def name(self) -> str:
        return self.spec.name


def build_article(spec: ArticleSpec) -> Article:
    """Mesh an article and compute its all-pairs geodesic distances."""
    if not spec.name or "/" in spec.name:
        raise ClothInputError(f"input 'name': article names must be non-empty and contain no "
                              f"'/', got {spec.name!r}")
    outline = garment_outline(spec.clothing_type, spec.dimensions)
    max_area = spec.max_area or max(PAPER_MAX_AREA, polygon_area(outline.points) / 75)
    planar = triangulate_outline(outline.points, max_area)
    mesh, _ = two_sided(planar)
    landmarks = {name: int(planar.corner_points[i]) for name, i in outline.landmarks.items()}
    configurations = {name: (landmarks[a], landmarks[b])
                      for name, (a, b) in outline.configurations.items()}
    return Article(spec, mesh, landmarks, configurations, outline.default_configuration,
                   geodesic_distances(mesh))


def geodesic_distances(mesh: ClothMesh) -> np.ndarray:
    """All-pairs geodesic distances on the rest surface (N×N, metres).

    Each pair's path starts as the edge-graph shortest path and is straightened by
    potpourri3d's edge-flip geodesic solver (Sharp & Crane 2020), which gives exact
    polyhedral geodesics on these flat two-layer meshes (the source used Mitchell et al.'s
    exact algorithm). The heat method, also in potpourri3d, is off by up to 50% on meshes
    this coarse with coincident layers, so it is not used.
    """
    n = mesh.n_vertices
    edges = edges_of(mesh.faces)
    lengths = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
    graph = coo_matrix((lengths, (edges[:, 0], edges[:, 1])), shape=(n, n))
    distances = np.asarray(dijkstra(graph, directed=False))
    solver = pp3d.EdgeFlipGeodesicSolver(mesh.vertices, mesh.faces)
    for i in range(n):
        for j in range(i + 1, n):
            path = solver.find_geodesic_path(i, j)
            length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
            if 0 < length < distances[i, j]:
                distances[i, j] = distances[j, i] = length
    return distances


def scaled_spec(spec: ArticleSpec, dimension: int, delta: float, name: str) -> ArticleSpec:
    """The same article with one dimension changed by ``delta`` metres (experiment 2 of
    section 3.3.2: "transformed versions of a ... differs from a by 10 cm in a single
    dimension")."""
    dims = list(spec.dimensions)
    dims[dimension] += delta
    return ArticleSpec(name, spec.clothing_type, (dims[0], dims[1], dims[2]), spec.max_area)
