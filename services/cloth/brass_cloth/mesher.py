"""Our own planar mesher: a conforming Delaunay triangulation of a garment outline with a
bound on triangle area (section 3.3.1: "an initial planar mesh with triangle areas
constrained to 15 cm²").

The source used Shewchuk's Triangle, which is free for non-commercial use only, so this
module does not. It samples the outline and a hexagonal lattice inside it, triangulates with
scipy's Qhull (BSD-style licence), splits every outline segment the triangulation does not
contain (so the outline is conforming and a triangle is inside exactly when its centroid is)
and inserts centroids of triangles above the area bound, until neither is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from .errors import ClothInputError

MAX_REFINEMENTS = 60
MAX_POINTS = 20_000


@dataclass(frozen=True)
class PlanarMesh:
    """Points (P×2), CCW triangles (T×3) and, for each outline corner, its point index; the
    first ``n_boundary`` points are the outline samples, in order, and no inner edge joins
    two of them (so the two-sided mesh built from it is a manifold)."""

    points: np.ndarray
    triangles: np.ndarray
    n_boundary: int
    corner_points: np.ndarray


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule for many points at once."""
    x, y = points[:, 0:1], points[:, 1:2]
    a, b = polygon, np.roll(polygon, -1, axis=0)
    straddles = (a[:, 1] > y) != (b[:, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        cross_x = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return np.asarray((straddles & (x < cross_x)).sum(axis=1) % 2 == 1)


def _distance_to_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ab = b - a
    t = np.clip(((points[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    nearest = a + t[..., None] * ab
    return np.asarray(np.linalg.norm(points[:, None, :] - nearest, axis=-1).min(axis=1))


def target_edge(max_area: float) -> float:
    """Edge length of an equilateral triangle of area ``max_area``."""
    return math.sqrt(4 * max_area / math.sqrt(3))


def _sample_outline(polygon: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    samples: list[np.ndarray] = []
    corners: list[int] = []
    for i, start in enumerate(polygon):
        end = polygon[(i + 1) % len(polygon)]
        pieces = max(1, math.ceil(float(np.linalg.norm(end - start)) / h))
        corners.append(len(samples))
        for k in range(pieces):
            samples.append(start + (end - start) * k / pieces)
    return np.array(samples), np.array(corners)


def _lattice(polygon: np.ndarray, h: float) -> np.ndarray:
    lo, hi = polygon.min(axis=0), polygon.max(axis=0)
    rows = np.arange(lo[1], hi[1] + h, h * math.sqrt(3) / 2)
    points = [np.column_stack([np.arange(lo[0] + (h / 2 if r % 2 else 0), hi[0] + h, h),
                               np.full(len(np.arange(lo[0] + (h / 2 if r % 2 else 0),
                                                     hi[0] + h, h)), v)])
              for r, v in enumerate(rows)]
    grid = np.vstack(points)
    inside = points_in_polygon(grid, polygon)
    grid = grid[inside]
    return grid[_distance_to_polygon(grid, polygon) > 0.45 * h]


def triangulate_outline(polygon: np.ndarray, max_area: float) -> PlanarMesh:
    """A conforming triangulation of a simple CCW polygon, every triangle ≤ ``max_area``."""
    if not (math.isfinite(max_area) and max_area > 0):
        raise ClothInputError(f"input 'max_area': must be > 0 m², got {max_area!r}")
    h = target_edge(max_area)
    boundary, corners = _sample_outline(polygon, h)
    interior = _lattice(polygon, h)
    for _ in range(MAX_REFINEMENTS):
        points = np.vstack([boundary, interior])
        if len(points) > MAX_POINTS:
            break
        triangles = _inside_triangles(points, polygon)
        missing = _missing_segments(triangles, len(boundary))
        if missing:
            interior = _drop_encroaching(interior, boundary, missing)
            boundary, corners = _split_segments(boundary, corners, missing)
            continue
        chords = _boundary_chords(triangles, len(boundary))
        if len(chords):
            # An inner edge between two outline points would join the two layers of the
            # two-sided mesh twice; its midpoint becomes an interior point instead.
            interior = np.vstack([interior, points[chords].mean(axis=1)])
            continue
        areas = triangle_areas(points, triangles)
        large = areas > max_area
        if large.any():
            interior = np.vstack([interior, points[triangles[large]].mean(axis=1)])
            continue
        return PlanarMesh(points, triangles, len(boundary), corners)
    raise ClothInputError(f"input 'outline': meshing did not converge within {MAX_REFINEMENTS}"
                          f" refinements and {MAX_POINTS} points; the outline may have a very "
                          "thin part, or max_area is far too small for it")


def _inside_triangles(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    simplices = Delaunay(points).simplices
    inside = points_in_polygon(points[simplices].mean(axis=1), polygon)
    # Qhull may return flat slivers along collinear outline samples; they are no triangles.
    scale = float(np.ptp(points, axis=0).max()) ** 2
    inside &= triangle_areas(points, simplices) > 1e-12 * scale
    triangles = simplices[inside]
    # Qhull's orientation varies; make every triangle counter-clockwise.
    flip = triangle_areas(points, triangles, signed=True) < 0
    triangles[flip] = triangles[flip][:, [0, 2, 1]]
    return np.asarray(triangles)


def _missing_segments(triangles: np.ndarray, n_boundary: int) -> list[int]:
    edges = {tuple(sorted(e)) for t in triangles.tolist()
             for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
    return [i for i in range(n_boundary)
            if tuple(sorted((i, (i + 1) % n_boundary))) not in edges]


def _boundary_chords(triangles: np.ndarray, n_boundary: int) -> np.ndarray:
    edges = np.unique(np.sort(np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]],
                                         triangles[:, [2, 0]]]), axis=1), axis=0)
    both = (edges < n_boundary).all(axis=1)
    consecutive = (edges[:, 1] - edges[:, 0] == 1) | (
        (edges[:, 0] == 0) & (edges[:, 1] == n_boundary - 1))
    return np.asarray(edges[both & ~consecutive])


def _drop_encroaching(interior: np.ndarray, boundary: np.ndarray,
                      missing: list[int]) -> np.ndarray:
    """Interior points inside a missing segment's diametral circle keep it out of the
    Delaunay triangulation however often it is split (Ruppert's rule): remove them."""
    a = boundary[missing]
    b = boundary[[(i + 1) % len(boundary) for i in missing]]
    mid, radius = (a + b) / 2, np.linalg.norm(b - a, axis=1) / 2
    d = np.linalg.norm(interior[:, None, :] - mid[None], axis=2)
    return np.asarray(interior[~(d < radius * 1.0001).any(axis=1)])


def _split_segments(boundary: np.ndarray, corners: np.ndarray,
                    missing: list[int]) -> tuple[np.ndarray, np.ndarray]:
    out: list[np.ndarray] = []
    new_index: list[int] = []
    split = set(missing)
    for i, point in enumerate(boundary):
        new_index.append(len(out))
        out.append(point)
        if i in split:
            out.append((point + boundary[(i + 1) % len(boundary)]) / 2)
    return np.array(out), np.array([new_index[c] for c in corners])


def triangle_areas(points: np.ndarray, triangles: np.ndarray, signed: bool = False) -> np.ndarray:
    p = points[triangles]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return np.asarray(area if signed else np.abs(area))
