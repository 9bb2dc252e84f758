"""Point cloud filters of the bundled ``brass/pointcloud_filter`` service.

This module owns the numeric core of the service: the self-occlusion filter of
A. Singh's dissertation "Benchmarks for Cloud Robotics" (ch. 6), in which a
robot removes the points that belong to its own body (the bounding boxes of its
links) before sending a cloud on to instance recognition, plus the usual
companions: an axis-aligned crop, voxel downsampling, and statistical and
radius outlier removal. It knows nothing about Brass, messages or transport;
everything operates on plain numpy arrays.

Conventions
-----------
* ``xyz`` is a floating-point array of shape ``(N, 3)`` (unorganized) or
  ``(H, W, 3)`` (organized, from a depth camera). Organized clouds may contain
  NaN points where depth was missing.
* Per-point attributes (``rgb`` uint8, ``normals`` float32, ...) share the
  leading shape of ``xyz``.
* Filters return a boolean ``keep`` mask of the leading shape, ``(N,)`` or
  ``(H, W)``, so several filters can be combined with ``&`` before a single
  :func:`apply_mask`. Points with a non-finite coordinate are never kept.
* Invalid arguments raise :class:`FilterInputError`, whose message starts with
  the argument's name and says what was expected.
"""

from __future__ import annotations

import operator
import os
from collections.abc import Collection, Mapping

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "FilterInputError",
    "apply_mask",
    "crop_box_mask",
    "oriented_boxes_mask",
    "quaternion_to_matrix",
    "radius_outlier_mask",
    "statistical_outlier_mask",
    "voxel_downsample",
]

# Points transformed per step in oriented_boxes_mask: bounds the float64
# temporaries to a few MB whatever the cloud size or number of boxes.
POINT_CHUNK = 262144

# Tolerance for accepting a matrix as a rotation: loose enough for float32
# transforms coming from a robot's TF tree, tight enough to catch scaled ones.
_ROTATION_TOLERANCE = 1e-3

# Voxel indices beyond this cannot be represented exactly in float64 before
# the cast to int64, so two distant points could share a voxel.
_MAX_VOXEL_INDEX = 2.0**52


def query_threads() -> int:
    """Threads for k-d tree queries: ``OMP_NUM_THREADS`` when set (a replica limited to one
    CPU gets 1, so replicas scale instead of contending), else all cores (-1)."""
    value = os.environ.get("OMP_NUM_THREADS", "")
    return int(value) if value.isdigit() and int(value) > 0 else -1


class FilterInputError(ValueError):
    """An argument of a filter has the wrong shape, dtype or value."""


# --------------------------------------------------------------------------
# Argument validation
# --------------------------------------------------------------------------


def _check_xyz(xyz: np.ndarray, name: str = "xyz") -> np.ndarray:
    array = np.asarray(xyz)
    if array.ndim not in (2, 3) or array.shape[-1] != 3:
        raise FilterInputError(
            f"{name}: expected shape (N, 3) or (H, W, 3), got {array.shape}"
        )
    if not np.issubdtype(array.dtype, np.floating):
        raise FilterInputError(
            f"{name}: expected a floating-point array (float32), got dtype {array.dtype}"
        )
    return array


def _check_vector3(value: np.ndarray, name: str) -> np.ndarray:
    vector = np.asarray(value, dtype=np.float64)
    if vector.shape != (3,):
        raise FilterInputError(f"{name}: expected shape (3,), got {vector.shape}")
    if not np.all(np.isfinite(vector)):
        raise FilterInputError(f"{name}: expected finite values, got {vector.tolist()}")
    return vector


def _check_float(value: float, name: str, *, positive: bool = False,
                 non_negative: bool = False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise FilterInputError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(number):
        raise FilterInputError(f"{name}: expected a finite number, got {value!r}")
    if positive and number <= 0:
        raise FilterInputError(f"{name}: expected a value > 0, got {value!r}")
    if non_negative and number < 0:
        raise FilterInputError(f"{name}: expected a value >= 0, got {value!r}")
    return number


def _check_int(value: int, name: str, minimum: int) -> int:
    # bool is an int subclass, but k_neighbors=True is always a mistake.
    if isinstance(value, (bool, np.bool_)):
        raise FilterInputError(f"{name}: expected an integer, got {value!r}")
    try:
        number = operator.index(value)
    except TypeError:
        raise FilterInputError(f"{name}: expected an integer, got {value!r}") from None
    if number < minimum:
        raise FilterInputError(f"{name}: expected an integer >= {minimum}, got {number}")
    return number


def _check_leading_shape(name: str, array: np.ndarray, leading: tuple[int, ...]) -> None:
    if array.shape[: len(leading)] != leading:
        raise FilterInputError(
            f"{name}: expected leading shape {leading} matching xyz, got {array.shape}"
        )


def _finite_rows(points: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(points), axis=-1)


def _flatten_leading(values: np.ndarray, leading: tuple[int, ...]) -> np.ndarray:
    """View ``values`` of shape ``leading + trailing`` as ``(prod(leading),) + trailing``."""
    array = np.asarray(values)
    return array.reshape(int(np.prod(leading)), *array.shape[len(leading):])


# --------------------------------------------------------------------------
# Crop and self-occlusion (oriented boxes)
# --------------------------------------------------------------------------


def crop_box_mask(xyz: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """Keep the points inside the axis-aligned box ``[box_min, box_max]`` (inclusive).

    Returns a boolean mask of shape ``xyz.shape[:-1]``; NaN points are False.
    """
    points = _check_xyz(xyz)
    low = _check_vector3(box_min, "box_min")
    high = _check_vector3(box_max, "box_max")
    if np.any(low > high):
        raise FilterInputError(
            f"box_min: expected box_min <= box_max on every axis, "
            f"got box_min={low.tolist()} and box_max={high.tolist()}"
        )
    # Comparisons with NaN are False, so missing-depth points drop out here.
    return np.all((points >= low) & (points <= high), axis=-1)


def quaternion_to_matrix(quaternions: np.ndarray) -> np.ndarray:
    """Convert ``(..., 4)`` quaternions in ``(x, y, z, w)`` order to ``(..., 3, 3)`` matrices.

    Quaternions are normalised first; zero-norm or non-finite ones are rejected.
    """
    return _quaternion_to_matrix(quaternions, "quaternions")


def _quaternion_to_matrix(quaternions: np.ndarray, name: str) -> np.ndarray:
    q = np.asarray(quaternions, dtype=np.float64)
    if q.ndim < 1 or q.shape[-1] != 4:
        raise FilterInputError(f"{name}: expected shape (..., 4) as (x, y, z, w), got {q.shape}")
    norms = np.linalg.norm(q, axis=-1)
    bad = ~np.isfinite(norms) | (norms < 1e-12)
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise FilterInputError(
            f"{name}: quaternion at index {index} is {q[index].tolist()}; "
            "expected a finite, non-zero (x, y, z, w) quaternion"
        )
    x, y, z, w = np.moveaxis(q / norms[..., None], -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def _check_rotations(rotations: np.ndarray, box_count: int) -> np.ndarray:
    array = np.asarray(rotations, dtype=np.float64)
    if array.shape == (box_count, 4):
        return _quaternion_to_matrix(array, "box_rotations")
    if array.shape != (box_count, 3, 3):
        raise FilterInputError(
            f"box_rotations: expected shape (K, 3, 3) matrices or (K, 4) (x, y, z, w) "
            f"quaternions matching {box_count} box centers, got {array.shape}"
        )
    deviation = np.abs(np.swapaxes(array, -1, -2) @ array - np.eye(3)).max(axis=(-2, -1))
    bad = ~(deviation <= _ROTATION_TOLERANCE)  # also catches NaN
    if np.any(bad):
        index = int(np.flatnonzero(bad)[0])
        raise FilterInputError(
            f"box_rotations: matrix {index} is not a rotation (R.T @ R differs from the "
            f"identity by {deviation[index]:.3g}); pass orthonormal matrices or quaternions"
        )
    return array


def _check_boxes(box_centers: np.ndarray, box_rotations: np.ndarray,
                 box_sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centers = np.asarray(box_centers, dtype=np.float64)
    if centers.ndim != 2 or centers.shape[1] != 3 or not np.all(np.isfinite(centers)):
        raise FilterInputError(
            f"box_centers: expected a finite array of shape (K, 3), got shape {centers.shape}"
        )
    box_count = len(centers)
    sizes = np.asarray(box_sizes, dtype=np.float64)
    if sizes.shape != (box_count, 3):
        raise FilterInputError(
            f"box_sizes: expected shape (K, 3) matching {box_count} box centers, got {sizes.shape}"
        )
    if not np.all(sizes >= 0) or not np.all(np.isfinite(sizes)):
        raise FilterInputError("box_sizes: expected finite edge lengths >= 0")
    return centers, _check_rotations(box_rotations, box_count), sizes


def oriented_boxes_mask(xyz: np.ndarray, box_centers: np.ndarray, box_rotations: np.ndarray,
                        box_sizes: np.ndarray, padding: float = 0.0) -> np.ndarray:
    """Self-occlusion filter: keep the points OUTSIDE all K oriented boxes.

    Each box ``k`` is centred at ``box_centers[k]`` (K, 3), has full edge lengths
    ``box_sizes[k]`` (K, 3) along its own axes, and its orientation in the cloud's
    frame is ``box_rotations[k]``: either (K, 3, 3) rotation matrices (box axes
    as columns) or (K, 4) quaternions in (x, y, z, w) order. ``padding`` grows
    every box by that distance on each side, to absorb calibration error.

    Returns a boolean mask of shape ``xyz.shape[:-1]``; NaN points are False.
    """
    points = _check_xyz(xyz)
    centers, rotations, sizes = _check_boxes(box_centers, box_rotations, box_sizes)
    half_extents = sizes / 2 + _check_float(padding, "padding", non_negative=True)
    flat = points.reshape(-1, 3)
    inside = _inside_any_box(flat, centers, rotations, half_extents)
    return (~inside & _finite_rows(flat)).reshape(points.shape[:-1])


def _inside_any_box(points: np.ndarray, centers: np.ndarray, rotations: np.ndarray,
                    half_extents: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(points), dtype=bool)
    for start in range(0, len(points), POINT_CHUNK):
        chunk = points[start:start + POINT_CHUNK].astype(np.float64)
        chunk_inside = inside[start:start + POINT_CHUNK]  # a view: updated in place
        for center, rotation, half in zip(centers, rotations, half_extents):
            # Row-vector form of R.T @ (p - c): the point in the box's own frame.
            local = (chunk - center) @ rotation
            chunk_inside |= np.all(np.abs(local) <= half, axis=1)
    return inside


# --------------------------------------------------------------------------
# Voxel downsampling
# --------------------------------------------------------------------------


def voxel_downsample(
    xyz: np.ndarray,
    voxel_size: float,
    attributes: Mapping[str, np.ndarray | None] | None = None,
    unit_vector_attributes: Collection[str] = ("normals",),
) -> tuple[np.ndarray, dict[str, np.ndarray | None]]:
    """Replace the points of each occupied voxel by their centroid.

    Voxels are the cubes ``floor(p / voxel_size)``. Each attribute (same leading
    shape as ``xyz``) is averaged over the voxel's points; integer attributes
    such as uint8 ``rgb`` are rounded back to their dtype, and attributes named
    in ``unit_vector_attributes`` (normals) are re-normalised (a voxel whose
    normals cancel out gets a zero vector). ``None`` attributes stay ``None``.
    NaN points are ignored.

    The output is always unorganized, ``(M, 3)`` float32 plus ``(M, ...)``
    attributes, sorted by voxel index: downsampling destroys the image
    structure of an organized cloud, so run it after anything that needs it.
    """
    points = _check_xyz(xyz)
    size = _check_float(voxel_size, "voxel_size", positive=True)
    leading = points.shape[:-1]
    attributes = _check_attributes(attributes or {}, leading)
    valid = _finite_rows(points).reshape(-1)
    valid_points = _flatten_leading(points, leading)[valid]
    inverse, voxel_count = _voxel_groups(valid_points, size)
    counts = np.bincount(inverse, minlength=voxel_count)
    averaged = {
        name: None if values is None else _average_attribute(
            _flatten_leading(values, leading)[valid], inverse, counts,
            unit_vector=name in unit_vector_attributes)
        for name, values in attributes.items()
    }
    return _group_mean(valid_points, inverse, counts).astype(np.float32), averaged


def _check_attributes(attributes: Mapping[str, np.ndarray | None],
                      leading: tuple[int, ...]) -> dict[str, np.ndarray | None]:
    checked = {name: None if values is None else np.asarray(values)
               for name, values in attributes.items()}
    for name, values in checked.items():
        if values is None:
            continue
        if not (np.issubdtype(values.dtype, np.number) or values.dtype == np.bool_):
            raise FilterInputError(f"{name}: expected a numeric array, got dtype {values.dtype}")
        _check_leading_shape(name, values, leading)
    return checked


def _voxel_groups(points: np.ndarray, voxel_size: float) -> tuple[np.ndarray, int]:
    """Voxel id (0..M-1, in voxel-index order) of each point, and M."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.intp), 0
    indices = np.floor(points.astype(np.float64) / voxel_size)
    if np.abs(indices).max() >= _MAX_VOXEL_INDEX:
        raise FilterInputError(
            f"voxel_size: {voxel_size!r} is too small for a cloud spanning "
            f"{np.ptp(points, axis=0).tolist()}; expected a larger voxel size"
        )
    indices = indices.astype(np.int64)
    indices -= indices.min(axis=0)
    extent = indices.max(axis=0) + 1
    # One int64 key per point makes np.unique a plain 1-D sort, several times
    # faster than unique over rows; fall back to rows if the key would overflow.
    if float(np.prod(extent.astype(np.float64))) < 2.0**62:
        keys = (indices[:, 0] * extent[1] + indices[:, 1]) * extent[2] + indices[:, 2]
        unique, inverse = np.unique(keys, return_inverse=True)
    else:
        unique, inverse = np.unique(indices, axis=0, return_inverse=True)
    return inverse.reshape(-1), len(unique)


def _group_mean(values: np.ndarray, inverse: np.ndarray, counts: np.ndarray) -> np.ndarray:
    columns = values.reshape(len(values), int(np.prod(values.shape[1:]))).astype(np.float64)
    # bincount with weights is the fastest grouped sum numpy has; one call per
    # column (3 for xyz or rgb) keeps it vectorised over the points.
    sums = np.zeros((len(counts), columns.shape[1]))
    for column in range(columns.shape[1]):
        sums[:, column] = np.bincount(inverse, weights=columns[:, column], minlength=len(counts))
    return (sums / counts[:, None]).reshape(len(counts), *values.shape[1:])


def _average_attribute(values: np.ndarray, inverse: np.ndarray, counts: np.ndarray,
                       unit_vector: bool) -> np.ndarray:
    mean = _group_mean(values, inverse, counts)
    if unit_vector:
        lengths = np.linalg.norm(mean, axis=-1, keepdims=True)
        mean = np.divide(mean, lengths, out=np.zeros_like(mean), where=lengths > 0)
    if np.issubdtype(values.dtype, np.integer) or values.dtype == np.bool_:
        # Truncating would bias colours darker; the mean of in-range values
        # stays in range, so rounding needs no clipping.
        mean = np.rint(mean)
    return mean.astype(values.dtype)


# --------------------------------------------------------------------------
# Outlier removal
# --------------------------------------------------------------------------


def statistical_outlier_mask(xyz: np.ndarray, k_neighbors: int = 20,
                             std_ratio: float = 2.0) -> np.ndarray:
    """Statistical outlier removal: drop points far from their k nearest neighbours.

    For each valid point the mean distance to its ``k_neighbors`` nearest
    neighbours is computed; points whose mean distance exceeds the global mean
    plus ``std_ratio`` standard deviations of those means are removed.
    Returns a mask of shape ``xyz.shape[:-1]``; NaN points are False.
    """
    points = _check_xyz(xyz)
    k = _check_int(k_neighbors, "k_neighbors", minimum=1)
    ratio = _check_float(std_ratio, "std_ratio")
    flat = points.reshape(-1, 3)
    valid = _finite_rows(flat)
    valid_count = int(valid.sum())
    if k >= valid_count:
        raise FilterInputError(
            f"k_neighbors: expected fewer than the {valid_count} valid (non-NaN) points, got {k}"
        )
    valid_points = flat[valid].astype(np.float64)
    # k + 1 because each point is its own nearest neighbour at distance 0.
    distances, _ = cKDTree(valid_points).query(valid_points, k=k + 1, workers=query_threads())
    mean_distances = distances[:, 1:].mean(axis=1)
    threshold = mean_distances.mean() + ratio * mean_distances.std()
    return _scatter(valid, mean_distances <= threshold, points.shape[:-1])


def radius_outlier_mask(xyz: np.ndarray, radius: float, min_neighbors: int) -> np.ndarray:
    """Keep the points with at least ``min_neighbors`` other points within ``radius``.

    Returns a mask of shape ``xyz.shape[:-1]``; NaN points are False.
    """
    points = _check_xyz(xyz)
    search_radius = _check_float(radius, "radius", positive=True)
    needed = _check_int(min_neighbors, "min_neighbors", minimum=0)
    flat = points.reshape(-1, 3)
    valid = _finite_rows(flat)
    valid_points = flat[valid].astype(np.float64)
    if len(valid_points) == 0:
        return valid.reshape(points.shape[:-1])
    counts = cKDTree(valid_points).query_ball_point(
        valid_points, r=search_radius, return_length=True, workers=query_threads())
    # The ball around a point always contains the point itself.
    return _scatter(valid, counts - 1 >= needed, points.shape[:-1])


def _scatter(valid: np.ndarray, valid_keep: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    keep = np.zeros(valid.shape, dtype=bool)
    keep[valid] = valid_keep
    return keep.reshape(shape)


# --------------------------------------------------------------------------
# Applying a mask
# --------------------------------------------------------------------------


def apply_mask(mask: np.ndarray, arrays: Mapping[str, np.ndarray | None],
               organized: bool) -> dict[str, np.ndarray | None]:
    """Apply a ``keep`` mask to ``xyz`` and its per-point attributes.

    ``arrays`` must contain ``"xyz"``; other entries share its leading shape,
    and ``None`` entries pass through as ``None``. Inputs are never modified.

    * Organized mode (``organized=True`` and ``xyz`` of shape (H, W, 3)): the
      (H, W) structure is preserved for downstream image-based recognition.
      Removed points become NaN in floating-point arrays (xyz, normals) and 0
      in integer ones (rgb). Pixels whose point was already missing (NaN, no
      depth) are left as they are: their colour is still what the camera saw.
    * Otherwise: every array is flattened to (M, ...) holding only the kept
      points; points with a NaN coordinate are always dropped.
    """
    xyz, keep = _check_mask_inputs(mask, arrays)
    leading = xyz.shape[:-1]
    if organized and xyz.ndim == 3:
        stays = keep | ~_finite_rows(xyz)   # only valid points are removed
        return {name: None if values is None else _blank_removed(np.asarray(values), stays)
                for name, values in arrays.items()}
    kept = (keep & _finite_rows(xyz)).reshape(-1)
    return {name: None if values is None else _flatten_leading(values, leading)[kept]
            for name, values in arrays.items()}


def _check_mask_inputs(mask: np.ndarray,
                       arrays: Mapping[str, np.ndarray | None]) -> tuple[np.ndarray, np.ndarray]:
    given = arrays.get("xyz")
    if given is None:
        raise FilterInputError(
            f"arrays: expected an 'xyz' entry, got keys {sorted(arrays)}"
        )
    xyz = _check_xyz(given)
    keep = np.asarray(mask)
    if keep.dtype != np.bool_ or keep.shape != xyz.shape[:-1]:
        raise FilterInputError(
            f"mask: expected a boolean array of shape {xyz.shape[:-1]} matching xyz, "
            f"got {keep.dtype} array of shape {keep.shape}"
        )
    for name, values in arrays.items():
        if values is not None:
            _check_leading_shape(name, np.asarray(values), xyz.shape[:-1])
    return xyz, keep


def _blank_removed(values: np.ndarray, keep: np.ndarray) -> np.ndarray:
    # NaN is how depth cameras already mark missing points; integer arrays
    # cannot hold NaN, so their removed points read as black / zero.
    blank = np.nan if np.issubdtype(values.dtype, np.floating) else 0
    result = values.copy()
    result[~keep] = blank
    return result
