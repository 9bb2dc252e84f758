"""Silhouette contours and their DTW features (section 3.2.2.3 of the source).

All contours live in the *gripper plane*: u horizontal along the line between the grippers
(the left gripper at u = +s/2, as in the source's x_l = (x, h/2, z)), v up, origin midway
between the grippers at their height, metres. A simulated configuration is seen along x (its
(y, z) coordinates are (u, v)); a robot back-projects its camera's silhouette onto the same
plane. Contours are closed, counter-clockwise, start at the point nearest the left gripper
and are resampled to a fixed number of points by arc length, so DTW costs are comparable.
Features are "the (x, y) pixel coordinates of the contour points and the first and second
derivatives with respect to the arc length s", weighted.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from .errors import ClothInputError

MIN_CONTOUR_POINTS = 10
RESAMPLED_POINTS = 120


@dataclass(frozen=True)
class FeatureWeights:
    """Weights of (u, v), (du/ds, dv/ds) and (d²u/ds², d²v/ds²) in the DTW cost."""

    position: float = 1.0
    tangent: float = 0.06
    curvature: float = 0.0015


def check_contour(contour: np.ndarray, where: str) -> np.ndarray:
    """A user contour as a float K×2 array; fewer than 10 points or non-finite values are a
    ClothInputError naming the input."""
    array = np.asarray(contour, dtype=float)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ClothInputError(f"input {where!r}: expected a K×2 contour (u, v in metres), got "
                              f"shape {array.shape}")
    if len(array) < MIN_CONTOUR_POINTS:
        raise ClothInputError(f"input {where!r}: a contour needs at least {MIN_CONTOUR_POINTS}"
                              f" points, got {len(array)}")
    if not np.isfinite(array).all():
        bad = int(np.flatnonzero(~np.isfinite(array).all(axis=1))[0])
        raise ClothInputError(f"input {where!r}: point {bad} is not finite (NaN or inf)")
    if np.ptp(array, axis=0).min() <= 0:
        raise ClothInputError(f"input {where!r}: the contour's points lie on a line")
    return array


def silhouette(points_uv: np.ndarray, faces: np.ndarray, pixel: float = 0.004) -> np.ndarray:
    """The outer boundary of the union of the triangles (points given in the plane), as a
    closed polyline in the same units, by rasterising at ``pixel`` and tracing."""
    origin = points_uv.min(axis=0) - 3 * pixel
    size = np.ceil((points_uv.max(axis=0) + 3 * pixel - origin) / pixel).astype(int) + 1
    mask = np.zeros((int(size[1]), int(size[0])), dtype=np.uint8)
    shift = 4
    pixels = np.round((points_uv - origin) / pixel * (1 << shift)).astype(np.int32)
    fill_triangles(mask, pixels[faces], shift)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise ClothInputError("input 'configuration': the silhouette is empty")
    largest = max(contours, key=cv2.contourArea)[:, 0, :].astype(float)
    return np.asarray(largest * pixel + origin)


def fill_triangles(mask: np.ndarray, triangles: np.ndarray, shift: int) -> None:
    """Paint each triangle (T×3×2 fixed-point pixels) on its own: ``cv2.fillPoly`` on many
    polygons at once would cancel where they overlap, as the two layers of a garment do."""
    for triangle in triangles:
        cv2.fillConvexPoly(mask, triangle, 255, lineType=cv2.LINE_8, shift=shift)


def configuration_contour(positions: np.ndarray, faces: np.ndarray, left_gripper_uv: np.ndarray,
                          n: int = RESAMPLED_POINTS, pixel: float = 0.004) -> np.ndarray:
    """The canonical contour of a simulated configuration seen along x."""
    outline = silhouette(positions[:, 1:3], faces, pixel)
    return canonical(outline, left_gripper_uv, n)


def canonical(contour: np.ndarray, start_near: np.ndarray, n: int = RESAMPLED_POINTS) -> np.ndarray:
    """Counter-clockwise, starting nearest ``start_near``, resampled to n points by arc
    length (closed: the last point is not the first repeated)."""
    c = np.asarray(contour, dtype=float)
    if _signed_area(c) < 0:
        c = c[::-1]
    start = int(np.argmin(np.linalg.norm(c - start_near, axis=1)))
    c = np.roll(c, -start, axis=0)
    closed = np.vstack([c, c[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    targets = np.linspace(0.0, s[-1], n, endpoint=False)
    return np.column_stack([np.interp(targets, s, closed[:, 0]),
                            np.interp(targets, s, closed[:, 1])])


def _signed_area(c: np.ndarray) -> float:
    u, v = c[:, 0], c[:, 1]
    return 0.5 * float(np.dot(u, np.roll(v, -1)) - np.dot(np.roll(u, -1), v))


def features(contour: np.ndarray, weights: FeatureWeights = FeatureWeights()) -> np.ndarray:
    """K×6 weighted features of a canonical contour: position and the first and second
    derivatives by arc length (periodic differences on a lightly smoothed curve)."""
    c = np.asarray(contour, dtype=float)
    length = float(np.linalg.norm(np.diff(np.vstack([c, c[:1]]), axis=0), axis=1).sum())
    ds = length / len(c)
    smooth = gaussian_filter1d(c, sigma=1.5, axis=0, mode="wrap")
    d1 = (np.roll(smooth, -1, axis=0) - np.roll(smooth, 1, axis=0)) / (2 * ds)
    d2 = (np.roll(smooth, -1, axis=0) - 2 * smooth + np.roll(smooth, 1, axis=0)) / ds ** 2
    d2 = gaussian_filter1d(d2, sigma=1.0, axis=0, mode="wrap")
    return np.ascontiguousarray(np.hstack([weights.position * c, weights.tangent * d1,
                                           weights.curvature * d2]))
