"""Scene segmentation of Section 2.2.4.1: the supporting table plane by RANSAC (planes that
disagree with gravity rejected, the highest remaining kept) and the points above it grouped
into candidate objects, each an image mask of the organized cloud."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from .config import DetectionConfig
from .errors import RecognitionInputError
from .geometry import Plane, fit_plane

# Without a gravity vector the camera is assumed upright: the image's down (+y) is gravity,
# trusted only loosely.
DEFAULT_GRAVITY = np.array([0.0, 1.0, 0.0])
DEFAULT_GRAVITY_ANGLE_DEG = 60.0
# Kinect-like sensors: axial noise and disparity quantisation grow with depth squared. The
# table's own extent is taken generously; what counts as above it is DetectionConfig's.
NOISE_PER_M2 = 0.006
TABLE_CELL_M = 0.01
# A horizontal plane with less support than this share of the largest one is the top of an
# object (a box standing on the table), not a table to look for objects on.
TABLE_MIN_SHARE = 0.2


@dataclass(frozen=True)
class Table:
    plane: Plane            # normal points up, away from gravity


def find_table(xyz: np.ndarray, gravity: np.ndarray | None, config: DetectionConfig,
               rng: np.random.Generator) -> Table:
    valid = np.isfinite(xyz).all(axis=2)
    points = xyz[valid].astype(np.float64)
    down = DEFAULT_GRAVITY if gravity is None else gravity / np.linalg.norm(gravity)
    max_angle = DEFAULT_GRAVITY_ANGLE_DEG if gravity is None else config.gravity_max_angle_deg
    if len(points) > 40000:
        points = points[rng.choice(len(points), 40000, replace=False)]
    minimum = max(200, int(0.05 * len(points)))
    remaining = points
    accepted: list[Plane] = []
    for _ in range(4):
        plane = fit_plane(remaining, config.plane_distance_m, config.plane_iterations, rng)
        if plane is None or plane.inliers < minimum:
            break
        normal = plane.normal if plane.normal @ down < 0 else -plane.normal
        offset = plane.offset if plane.normal @ down < 0 else -plane.offset
        up = Plane(normal, offset, plane.inliers)
        if np.degrees(np.arccos(np.clip(-normal @ down, -1, 1))) <= max_angle:
            accepted.append(up)
        remaining = remaining[np.abs(up.distance(remaining)) >= config.plane_distance_m]
    if not accepted:
        raise RecognitionInputError(
            "input 'point_cloud': no table plane found (expected a supporting plane "
            f"perpendicular to gravity within {max_angle:g} degrees covering at least 5% of "
            "the valid points)")
    # highest along "up" (the plane whose points lie furthest against gravity) of the
    # planes large enough to be a table
    largest = max(p.inliers for p in accepted)
    tables = [p for p in accepted if p.inliers >= TABLE_MIN_SHARE * largest]
    heights = [-(p.offset) for p in tables]
    return Table(tables[int(np.argmax(heights))])


def object_pixels(xyz: np.ndarray, table: Table, config: DetectionConfig) -> np.ndarray:
    """Pixels above the table and over it: higher than the sensor's depth noise (which
    grows with the square of depth) and inside the convex hull of the table's points."""
    with np.errstate(invalid="ignore"):
        height = table.plane.distance(xyz)
        above = (height > table_band(xyz, config)) & (height < config.max_height_m)
        on_plane = np.abs(height) < config.plane_distance_m + NOISE_PER_M2 * xyz[..., 2] ** 2
    return above & _over_table(xyz, table, _largest_region(on_plane), above)


def table_band(xyz: np.ndarray, config: DetectionConfig) -> np.ndarray:
    """How high above the table points (..., 3) may be and still be the table: the
    sensor's depth noise, which grows with the square of depth."""
    return np.asarray(config.min_height_m + config.height_noise_per_m2 * xyz[..., 2] ** 2)


def on_table(xyz: np.ndarray, plane: Plane, config: DetectionConfig) -> np.ndarray:
    """Which points (..., 3) are the table (or below it), not an object."""
    with np.errstate(invalid="ignore"):
        return np.asarray(plane.distance(xyz) <= table_band(xyz, config))


def _largest_region(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected region of ``mask`` (the table, not walls meeting its
    plane further back)."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(  # type: ignore[call-overload]
        mask.astype(np.uint8), connectivity=8)
    if count <= 1:
        return mask
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _over_table(xyz: np.ndarray, table: Table, on_plane: np.ndarray,
                above: np.ndarray) -> np.ndarray:
    normal = table.plane.normal
    e1 = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    basis = np.stack([e1, e2], axis=1)
    flat = xyz[on_plane] @ basis
    if len(flat) < 3:
        return np.zeros(above.shape, bool)
    low = flat.min(axis=0)
    cells = np.floor((flat - low) / TABLE_CELL_M).astype(np.int32)
    size = cells.max(axis=0) + 1
    grid = np.zeros((int(size[1]), int(size[0])), np.uint8)
    hull = cv2.convexHull(cells.reshape(-1, 1, 2))
    cv2.fillConvexPoly(grid, hull, 1)
    out = np.zeros(above.shape, bool)
    rows, cols = np.nonzero(above)
    if len(rows) == 0:
        return out
    where = np.floor((xyz[rows, cols] @ basis - low) / TABLE_CELL_M).astype(np.int64)
    inside = ((where[:, 0] >= 0) & (where[:, 0] < size[0]) & (where[:, 1] >= 0)
              & (where[:, 1] < size[1]))
    inside[inside] = grid[where[inside, 1], where[inside, 0]] > 0
    out[rows[inside], cols[inside]] = True
    return out


def cluster_pixels(xyz: np.ndarray, candidates: np.ndarray, config: DetectionConfig,
                   min_points: int) -> list[np.ndarray]:
    """Masks of Euclidean clusters among ``candidates`` pixels: neighbours (1 or 2 pixels
    apart, so a dropped depth pixel does not split an object) closer than the gap."""
    h, w = candidates.shape
    ids = np.full((h, w), -1, np.int64)
    ys, xs = np.nonzero(candidates)
    ids[ys, xs] = np.arange(len(ys))
    if len(ys) == 0:
        return []
    rows_a, rows_b = [], []
    for dy, dx in ((0, 1), (1, 0), (0, 2), (2, 0), (1, 1), (1, -1)):
        a, b = _shifted(ids, dy, dx)
        pa, pb = _shifted(xyz, dy, dx)
        both = (a >= 0) & (b >= 0)
        close = np.linalg.norm(pa[both] - pb[both], axis=1) < config.cluster_gap_m
        rows_a.append(a[both][close])
        rows_b.append(b[both][close])
    a_all, b_all = np.concatenate(rows_a), np.concatenate(rows_b)
    graph = sparse.coo_matrix((np.ones(len(a_all)), (a_all, b_all)), shape=(len(ys), len(ys)))
    count, labels = connected_components(graph, directed=False)
    sizes = np.bincount(labels, minlength=count)
    masks = []
    for label in np.flatnonzero(sizes >= min_points):
        mask = np.zeros((h, w), bool)
        pick = labels == label
        mask[ys[pick], xs[pick]] = True
        masks.append(mask)
    return masks


def _shifted(array: np.ndarray, dy: int, dx: int) -> tuple[np.ndarray, np.ndarray]:
    """Views pairing each pixel (y, x) with (y + dy, x + dx), for dy >= 0."""
    h, w = array.shape[:2]
    a = array[0:h - dy, max(0, -dx):w - max(0, dx)]
    b = array[dy:h, max(0, dx):w - max(0, -dx)]
    return a, b
