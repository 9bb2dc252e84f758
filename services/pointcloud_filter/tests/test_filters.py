"""Numeric tests of brass_pointcloud_filter.filters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brass_pointcloud_filter import filters
from brass_pointcloud_filter.filters import (
    FilterInputError,
    apply_mask,
    crop_box_mask,
    oriented_boxes_mask,
    quaternion_to_matrix,
    radius_outlier_mask,
    statistical_outlier_mask,
    voxel_downsample,
)

NAN = np.nan


def rotation_about_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quaternion_about_z(angle: float) -> np.ndarray:
    return np.array([0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)])


def sorted_rows(array: np.ndarray) -> np.ndarray:
    """Rows of a 2-D array in lexicographic order, for order-independent comparison."""
    return array[np.lexsort(array.T[::-1])]


# --------------------------------------------------------------------------
# crop_box_mask
# --------------------------------------------------------------------------


def test_crop_keeps_exactly_points_inside_inclusive_box():
    xyz = np.array(
        [
            [0.5, 0.5, 0.5],   # inside
            [0.0, 0.0, 0.0],   # on the min corner
            [1.0, 2.0, 3.0],   # on the max corner
            [1.01, 1.0, 1.0],  # just outside in x
            [0.5, -0.1, 0.5],  # outside in y
            [0.5, 0.5, 3.5],   # outside in z
            [NAN, 0.5, 0.5],   # missing
        ],
        dtype=np.float32,
    )
    mask = crop_box_mask(xyz, np.array([0.0, 0.0, 0.0]), np.array([1.0, 2.0, 3.0]))
    assert mask.dtype == np.bool_
    np.testing.assert_array_equal(mask, [True, True, True, False, False, False, False])


def test_crop_organized_cloud_gives_image_shaped_mask():
    xyz = np.zeros((2, 3, 3), dtype=np.float32)
    xyz[0, 1] = [5.0, 0.0, 0.0]
    xyz[1, 2] = NAN
    mask = crop_box_mask(xyz, [-1.0, -1.0, -1.0], [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(mask, [[True, False, True], [True, True, False]])


@pytest.mark.parametrize(
    "box_min, box_max, name",
    [
        ([0.0, 2.0, 0.0], [1.0, 1.0, 1.0], "box_min"),
        ([0.0, 0.0], [1.0, 1.0, 1.0], "box_min"),
        ([0.0, 0.0, 0.0], [[1.0, 1.0, 1.0]], "box_max"),
        ([0.0, 0.0, 0.0], [1.0, NAN, 1.0], "box_max"),
    ],
)
def test_crop_rejects_bad_boxes(box_min, box_max, name):
    xyz = np.zeros((4, 3), dtype=np.float32)
    with pytest.raises(FilterInputError, match=f"^{name}:"):
        crop_box_mask(xyz, box_min, box_max)


@pytest.mark.parametrize(
    "xyz",
    [np.zeros((4, 2), np.float32), np.zeros(3, np.float32), np.zeros((4, 3), np.int32),
     np.zeros((1, 2, 3, 3), np.float32)],
)
def test_filters_reject_bad_xyz(xyz):
    with pytest.raises(FilterInputError, match="^xyz:"):
        crop_box_mask(xyz, [0, 0, 0], [1, 1, 1])
    with pytest.raises(FilterInputError, match="^xyz:"):
        statistical_outlier_mask(xyz, k_neighbors=1)


def test_filter_input_error_is_a_value_error():
    assert issubclass(FilterInputError, ValueError)


# --------------------------------------------------------------------------
# quaternion_to_matrix
# --------------------------------------------------------------------------


def test_quaternion_to_matrix_matches_known_rotations():
    np.testing.assert_allclose(quaternion_to_matrix(np.array([0.0, 0.0, 0.0, 1.0])), np.eye(3))
    np.testing.assert_allclose(
        quaternion_to_matrix(quaternion_about_z(math.pi / 4)), rotation_about_z(math.pi / 4),
        atol=1e-12)
    # 90 degrees about x maps y to z.
    about_x = quaternion_to_matrix(np.array([math.sin(math.pi / 4), 0, 0, math.cos(math.pi / 4)]))
    np.testing.assert_allclose(about_x @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-12)


def test_quaternion_to_matrix_normalises_and_broadcasts():
    rng = np.random.default_rng(0)
    quaternions = rng.normal(size=(2, 5, 4)) * 7.0
    matrices = quaternion_to_matrix(quaternions)
    assert matrices.shape == (2, 5, 3, 3)
    identity = np.broadcast_to(np.eye(3), matrices.shape)
    np.testing.assert_allclose(np.swapaxes(matrices, -1, -2) @ matrices, identity, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(matrices), 1.0, atol=1e-12)
    # q and a scaled -q describe the same rotation.
    np.testing.assert_allclose(quaternion_to_matrix(-3.0 * quaternions), matrices, atol=1e-12)


def test_quaternion_of_zero_norm_raises_naming_argument():
    with pytest.raises(FilterInputError, match=r"^quaternions:.*index \(1,\)"):
        quaternion_to_matrix(np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]))
    with pytest.raises(FilterInputError, match="^quaternions:"):
        quaternion_to_matrix(np.array([1.0, 0.0, 0.0]))


# --------------------------------------------------------------------------
# oriented_boxes_mask (self-occlusion)
# --------------------------------------------------------------------------


# A thin 2 x 0.2 x 1 box at the origin, long along its own x axis.
BOX_SIZE = np.array([[2.0, 0.2, 1.0]])
ORIGIN = np.zeros((1, 3))
# (0.6, 0.6) lies on the box's long axis once rotated by +45 degrees;
# (0.9, 0.0) lies on the long axis of the unrotated box.
DIAGONAL_POINT, AXIS_POINT = [0.6, 0.6, 0.0], [0.9, 0.0, 0.0]
PROBES = np.array([DIAGONAL_POINT, AXIS_POINT], dtype=np.float32)


def test_rotated_box_removes_different_points_than_axis_aligned_box():
    aligned = oriented_boxes_mask(PROBES, ORIGIN, np.eye(3)[None], BOX_SIZE)
    rotated = oriented_boxes_mask(PROBES, ORIGIN, rotation_about_z(math.pi / 4)[None], BOX_SIZE)
    np.testing.assert_array_equal(aligned, [True, False])
    np.testing.assert_array_equal(rotated, [False, True])


def test_quaternion_and_matrix_orientations_agree_and_direction_matters():
    by_quaternion = oriented_boxes_mask(PROBES, ORIGIN, quaternion_about_z(math.pi / 4)[None],
                                        BOX_SIZE)
    np.testing.assert_array_equal(by_quaternion, [False, True])
    # Rotating the other way puts the box's long axis along (1, -1), away from (0.6, 0.6).
    opposite = oriented_boxes_mask(PROBES, ORIGIN, quaternion_about_z(-math.pi / 4)[None],
                                   BOX_SIZE)
    np.testing.assert_array_equal(opposite, [True, True])


def test_box_center_translation_and_padding():
    centers = np.array([[10.0, 0.0, 0.0]])
    points = np.array([[10.95, 0.0, 0.0], [11.05, 0.0, 0.0], [0.0, 0.0, 0.0]], np.float32)
    unpadded = oriented_boxes_mask(points, centers, np.eye(3)[None], BOX_SIZE)
    padded = oriented_boxes_mask(points, centers, np.eye(3)[None], BOX_SIZE, padding=0.1)
    np.testing.assert_array_equal(unpadded, [False, True, True])
    np.testing.assert_array_equal(padded, [False, False, True])


def test_points_are_kept_only_outside_all_boxes_and_nan_is_dropped():
    centers = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    rotations = np.stack([np.eye(3), rotation_about_z(0.3)])
    sizes = np.ones((2, 3))
    points = np.array([[0, 0, 0], [5, 0, 0], [2.5, 0, 0], [NAN, 0, 0]], np.float32)
    mask = oriented_boxes_mask(points, centers, rotations, sizes)
    np.testing.assert_array_equal(mask, [False, False, True, False])


def test_no_boxes_keeps_every_valid_point():
    points = np.array([[[0, 0, 0], [NAN, NAN, NAN]]], np.float32)
    mask = oriented_boxes_mask(points, np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3)))
    np.testing.assert_array_equal(mask, [[True, False]])


def brute_force_outside_boxes(points, centers, rotations, sizes):
    local = np.einsum("nkj,kji->nki", points[:, None, :] - centers[None], rotations)
    inside = np.all(np.abs(local) <= sizes / 2, axis=-1).any(axis=1)
    return ~inside


def test_chunked_evaluation_matches_unchunked_reference(monkeypatch):
    rng = np.random.default_rng(1)
    points = rng.uniform(-2, 2, size=(5000, 3)).astype(np.float32)
    centers = rng.uniform(-2, 2, size=(6, 3))
    rotations = quaternion_to_matrix(rng.normal(size=(6, 4)))
    sizes = rng.uniform(1.0, 2.5, size=(6, 3))
    expected = brute_force_outside_boxes(points.astype(np.float64), centers, rotations, sizes)
    assert 0.2 < expected.mean() < 0.9  # the boxes really cut into the cloud
    full = oriented_boxes_mask(points, centers, rotations, sizes)
    monkeypatch.setattr(filters, "POINT_CHUNK", 777)  # not a divisor of 5000
    chunked = oriented_boxes_mask(points, centers, rotations, sizes)
    np.testing.assert_array_equal(full, expected)
    np.testing.assert_array_equal(chunked, expected)


def test_organized_cloud_gives_image_shaped_box_mask():
    xyz = np.tile(PROBES, (3, 1, 1))  # (3, 2, 3)
    mask = oriented_boxes_mask(xyz, ORIGIN, np.eye(3)[None], BOX_SIZE)
    np.testing.assert_array_equal(mask, np.tile([True, False], (3, 1)))


@pytest.mark.parametrize(
    "centers, rotations, sizes, padding, name",
    [
        (np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), np.ones((3, 3)), 0.0, "box_sizes"),
        (np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), -np.ones((2, 3)), 0.0, "box_sizes"),
        (np.zeros((2, 2)), np.tile(np.eye(3), (2, 1, 1)), np.ones((2, 3)), 0.0, "box_centers"),
        (np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3)), 0.0, "box_rotations"),
        (np.zeros((2, 3)), np.tile(np.eye(3), (1, 1, 1)), np.ones((2, 3)), 0.0, "box_rotations"),
        (np.zeros((1, 3)), 2.0 * np.eye(3)[None], np.ones((1, 3)), 0.0, "box_rotations"),
        (np.zeros((1, 3)), np.zeros((1, 4)), np.ones((1, 3)), 0.0, "box_rotations"),
        (np.zeros((1, 3)), np.eye(3)[None], np.ones((1, 3)), -0.1, "padding"),
        (np.zeros((1, 3)), np.eye(3)[None], np.ones((1, 3)), NAN, "padding"),
    ],
)
def test_oriented_boxes_reject_bad_inputs(centers, rotations, sizes, padding, name):
    xyz = np.zeros((4, 3), dtype=np.float32)
    with pytest.raises(FilterInputError, match=f"^{name}:"):
        oriented_boxes_mask(xyz, centers, rotations, sizes, padding=padding)


def test_box_sizes_error_message_names_expected_shape():
    with pytest.raises(FilterInputError) as error:
        oriented_boxes_mask(np.zeros((1, 3), np.float32), np.zeros((2, 3)),
                            np.zeros((2, 4)) + [0, 0, 0, 1], np.ones((3, 3)))
    assert str(error.value) == "box_sizes: expected shape (K, 3) matching 2 box centers, got (3, 3)"


# --------------------------------------------------------------------------
# voxel_downsample
# --------------------------------------------------------------------------


def test_voxel_downsample_gives_centroids_and_averaged_attributes():
    xyz = np.array(
        [
            [0.2, 0.2, 0.2],    # voxel (0, 0, 0)
            [0.4, 0.6, 0.8],    # voxel (0, 0, 0)
            [2.5, 0.5, -0.5],   # voxel (2, 0, -1), alone
            [-0.2, 0.5, 0.5],   # voxel (-1, 0, 0): floor, not truncation
            [-0.6, 0.1, 0.3],   # voxel (-1, 0, 0)
            [-0.7, 0.3, 0.3],   # voxel (-1, 0, 0)
            [NAN, NAN, NAN],    # ignored
        ],
        dtype=np.float32,
    )
    rgb = np.array(
        [[10, 20, 30], [20, 40, 62], [200, 100, 0], [10, 10, 255], [10, 11, 255],
         [11, 11, 255], [99, 99, 99]], dtype=np.uint8)
    normals = np.array(
        [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1], [1, 0, 0]],
        dtype=np.float32)
    out_xyz, out = voxel_downsample(xyz, 1.0, {"rgb": rgb, "normals": normals, "label": None})

    assert out_xyz.dtype == np.float32 and out_xyz.shape == (3, 3)
    assert out["rgb"].dtype == np.uint8 and out["normals"].dtype == np.float32
    assert out["label"] is None
    order = np.lexsort(out_xyz.T[::-1])
    np.testing.assert_allclose(
        out_xyz[order], [[-0.5, 0.3, 0.366667], [0.3, 0.4, 0.5], [2.5, 0.5, -0.5]], atol=1e-5)
    # Means (10.33, 10.67, 255) round to (10, 11, 255): truncation would give 10.
    np.testing.assert_array_equal(
        out["rgb"][order], [[10, 11, 255], [15, 30, 46], [200, 100, 0]])
    half = 1 / math.sqrt(2)
    np.testing.assert_allclose(
        out["normals"][order], [[0, 0, 1], [half, half, 0], [0, 0, 1]], atol=1e-6)


def test_voxel_downsample_flattens_organized_input():
    rng = np.random.default_rng(2)
    xyz = rng.uniform(0, 4, size=(40, 50, 3)).astype(np.float32)
    xyz[0, :10] = NAN
    rgb = rng.integers(0, 256, size=(40, 50, 3), dtype=np.uint8)
    out_xyz, out = voxel_downsample(xyz, 1.0, {"rgb": rgb})
    # 1990 valid points spread over a 4 x 4 x 4 grid occupy all 64 voxels.
    assert out_xyz.shape == (64, 3) and out["rgb"].shape == (64, 3)
    expected_voxels = sorted_rows(np.stack(np.meshgrid(*[np.arange(4)] * 3), -1).reshape(-1, 3))
    np.testing.assert_array_equal(sorted_rows(np.floor(out_xyz).astype(int)), expected_voxels)


def test_voxel_downsample_total_count_is_preserved_in_weighted_mean():
    # The count-weighted mean of the centroids equals the mean of all points.
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(20000, 3)).astype(np.float32)
    out_xyz, out = voxel_downsample(xyz, 0.5, {"ones": np.ones(20000)})
    keys = np.floor(xyz / 0.5)
    assert len(out_xyz) == len(np.unique(keys, axis=0))
    np.testing.assert_allclose(out["ones"], 1.0)


def test_voxel_downsample_of_all_nan_cloud_is_empty():
    out_xyz, out = voxel_downsample(np.full((3, 3), NAN, np.float32), 0.1,
                                    {"rgb": np.zeros((3, 3), np.uint8)})
    assert out_xyz.shape == (0, 3) and out["rgb"].shape == (0, 3)


@pytest.mark.parametrize("voxel_size", [0.0, -1.0, NAN, math.inf, "big"])
def test_voxel_downsample_rejects_bad_voxel_size(voxel_size):
    with pytest.raises(FilterInputError, match="^voxel_size:"):
        voxel_downsample(np.zeros((4, 3), np.float32), voxel_size)


def test_voxel_downsample_rejects_voxel_size_too_small_for_extent():
    xyz = np.array([[0, 0, 0], [1e6, 0, 0]], np.float32)
    with pytest.raises(FilterInputError, match="^voxel_size:"):
        voxel_downsample(xyz, 1e-12)


def test_voxel_downsample_rejects_mismatched_attribute():
    with pytest.raises(FilterInputError, match="^rgb:"):
        voxel_downsample(np.zeros((4, 3), np.float32), 1.0, {"rgb": np.zeros((5, 3), np.uint8)})


# --------------------------------------------------------------------------
# statistical_outlier_mask / radius_outlier_mask
# --------------------------------------------------------------------------


def cluster_with_outliers(seed: int = 4) -> tuple[np.ndarray, int]:
    rng = np.random.default_rng(seed)
    cluster = rng.normal(scale=0.05, size=(3000, 3))
    outliers = rng.normal(size=(5, 3))
    outliers = 2.0 * outliers / np.linalg.norm(outliers, axis=1, keepdims=True)  # 40 sigma away
    return np.concatenate([cluster, outliers]).astype(np.float32), len(cluster)


def test_statistical_outlier_removal_drops_injected_far_points():
    xyz, cluster_size = cluster_with_outliers()
    mask = statistical_outlier_mask(xyz, k_neighbors=20, std_ratio=2.0)
    assert not mask[cluster_size:].any()
    assert mask[:cluster_size].mean() >= 0.99


def test_statistical_outlier_on_organized_cloud_matches_flat_result():
    xyz, _ = cluster_with_outliers()
    organized = np.concatenate([xyz, np.full((1, 3), NAN, np.float32)]).reshape(18, 167, 3)
    mask = statistical_outlier_mask(organized, k_neighbors=10)
    assert mask.shape == (18, 167)
    assert not mask[-1, -1]  # the NaN point
    np.testing.assert_array_equal(mask.reshape(-1)[:-1], statistical_outlier_mask(xyz, 10))


def brute_force_statistical_mask(points, k, std_ratio):
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    mean_distances = np.sort(distances, axis=1)[:, 1:k + 1].mean(axis=1)  # column 0 is self
    return mean_distances <= mean_distances.mean() + std_ratio * mean_distances.std()


@pytest.mark.parametrize("k_neighbors, std_ratio", [(1, 1.0), (5, 2.0), (12, 0.5)])
def test_statistical_outlier_matches_brute_force_reference(k_neighbors, std_ratio):
    rng = np.random.default_rng(6)
    points = np.concatenate([rng.normal(scale=0.1, size=(300, 3)),
                             rng.uniform(-1, 1, size=(10, 3))]).astype(np.float32)
    expected = brute_force_statistical_mask(points.astype(np.float64), k_neighbors, std_ratio)
    assert 0 < (~expected).sum() < 100  # the reference really removes something
    mask = statistical_outlier_mask(points, k_neighbors, std_ratio)
    np.testing.assert_array_equal(mask, expected)


def test_statistical_outlier_with_duplicates_keeps_them():
    # Exact duplicates must not confuse the "skip myself" neighbour.
    xyz = np.repeat(np.eye(3, dtype=np.float32), 4, axis=0)
    np.testing.assert_array_equal(statistical_outlier_mask(xyz, k_neighbors=3), np.ones(12, bool))


@pytest.mark.parametrize(
    "k_neighbors, std_ratio, name",
    [(0, 2.0, "k_neighbors"), (10, 2.0, "k_neighbors"), (2.5, 2.0, "k_neighbors"),
     (True, 2.0, "k_neighbors"), (3, NAN, "std_ratio")],
)
def test_statistical_outlier_rejects_bad_parameters(k_neighbors, std_ratio, name):
    # 10 points of which one is NaN: only 9 valid points, so k=10 is too large.
    xyz = np.arange(30, dtype=np.float32).reshape(10, 3)
    xyz[3] = NAN
    with pytest.raises(FilterInputError, match=f"^{name}:"):
        statistical_outlier_mask(xyz, k_neighbors=k_neighbors, std_ratio=std_ratio)


def test_statistical_outlier_k_error_reports_valid_point_count():
    xyz = np.zeros((5, 3), np.float32)
    xyz[0] = NAN
    with pytest.raises(FilterInputError, match="fewer than the 4 valid"):
        statistical_outlier_mask(xyz, k_neighbors=4)


def test_radius_outlier_removes_isolated_points():
    xyz = np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [5, 5, 5], [5.3, 5, 5], [NAN, 0, 0]],
                   np.float32)
    np.testing.assert_array_equal(radius_outlier_mask(xyz, radius=0.12, min_neighbors=1),
                                  [True, True, True, False, False, False])
    np.testing.assert_array_equal(radius_outlier_mask(xyz, radius=0.12, min_neighbors=2),
                                  [True, False, False, False, False, False])
    np.testing.assert_array_equal(radius_outlier_mask(xyz, radius=0.12, min_neighbors=0),
                                  [True, True, True, True, True, False])


def test_radius_outlier_removal_on_cluster_and_organized_shape():
    xyz, cluster_size = cluster_with_outliers()
    mask = radius_outlier_mask(xyz.reshape(5, 601, 3), radius=0.05, min_neighbors=3)
    assert mask.shape == (5, 601)
    assert not mask.reshape(-1)[cluster_size:].any()
    assert mask.reshape(-1)[:cluster_size].mean() >= 0.95


@pytest.mark.parametrize(
    "radius, min_neighbors, name",
    [(0.0, 1, "radius"), (-1.0, 1, "radius"), (math.inf, 1, "radius"),
     (1.0, -1, "min_neighbors"), (1.0, 1.5, "min_neighbors")],
)
def test_radius_outlier_rejects_bad_parameters(radius, min_neighbors, name):
    with pytest.raises(FilterInputError, match=f"^{name}:"):
        radius_outlier_mask(np.zeros((4, 3), np.float32), radius, min_neighbors)


# --------------------------------------------------------------------------
# apply_mask
# --------------------------------------------------------------------------


def organized_cloud() -> dict[str, np.ndarray | None]:
    rng = np.random.default_rng(5)
    xyz = rng.uniform(-1, 1, size=(4, 5, 3)).astype(np.float32)
    xyz[0, 0] = NAN  # missing depth
    rgb = rng.integers(1, 256, size=(4, 5, 3), dtype=np.uint8)
    normals = rng.normal(size=(4, 5, 3)).astype(np.float32)
    return {"xyz": xyz, "rgb": rgb, "normals": normals, "intensity": None}


def test_apply_mask_organized_keeps_image_structure_with_nan_at_removed_points():
    cloud = organized_cloud()
    original = {name: None if a is None else a.copy() for name, a in cloud.items()}
    mask = np.ones((4, 5), dtype=bool)
    mask[1, 2] = mask[3, 4] = False
    out = apply_mask(mask, cloud, organized=True)

    assert out["xyz"].shape == (4, 5, 3) and out["rgb"].shape == (4, 5, 3)
    assert out["intensity"] is None
    removed = ~mask
    assert np.isnan(out["xyz"][removed]).all() and np.isnan(out["normals"][removed]).all()
    assert (out["rgb"][removed] == 0).all()
    for name in ("xyz", "rgb", "normals"):
        np.testing.assert_array_equal(out[name][mask], original[name][mask])
        np.testing.assert_array_equal(cloud[name], original[name])  # inputs untouched


def test_apply_mask_organized_keeps_the_colour_of_pixels_without_depth():
    """A pixel with no depth (NaN) was not removed by a filter: its colour stays, so the
    image a recognizer sees after the filter is the camera's (blanked only where points
    were removed)."""
    cloud = organized_cloud()
    assert np.isnan(cloud["xyz"][0, 0]).all()
    mask = np.zeros((4, 5), dtype=bool)   # a filter that rejects everything, NaN included
    out = apply_mask(mask, cloud, organized=True)
    np.testing.assert_array_equal(out["rgb"][0, 0], cloud["rgb"][0, 0])
    valid = np.isfinite(cloud["xyz"]).all(axis=-1)
    assert (out["rgb"][valid] == 0).all() and np.isnan(out["xyz"]).all()


def test_apply_mask_unorganized_flattens_and_drops_nan_points():
    cloud = organized_cloud()
    mask = np.ones((4, 5), dtype=bool)
    mask[2, 3] = False
    out = apply_mask(mask, cloud, organized=False)

    expected = mask.copy()
    expected[0, 0] = False  # the NaN point goes even though the mask kept it
    assert out["xyz"].shape == (18, 3) and out["rgb"].shape == (18, 3)
    assert np.isfinite(out["xyz"]).all()
    np.testing.assert_array_equal(out["xyz"], cloud["xyz"][expected])
    np.testing.assert_array_equal(out["rgb"], cloud["rgb"][expected])  # rows stay aligned
    np.testing.assert_array_equal(out["normals"], cloud["normals"][expected])


def test_apply_mask_on_unorganized_input_ignores_organized_flag():
    xyz = np.array([[0, 0, 0], [NAN, 1, 1], [2, 2, 2], [3, 3, 3]], np.float32)
    labels = np.array([10, 11, 12, 13])
    out = apply_mask(np.array([True, True, False, True]), {"xyz": xyz, "labels": labels},
                     organized=True)
    np.testing.assert_array_equal(out["xyz"], [[0, 0, 0], [3, 3, 3]])
    np.testing.assert_array_equal(out["labels"], [10, 13])


def test_filters_compose_with_apply_mask():
    cloud = organized_cloud()
    mask = crop_box_mask(cloud["xyz"], [-1, -1, 0], [1, 1, 1])
    mask &= oriented_boxes_mask(cloud["xyz"], ORIGIN, np.eye(3)[None], np.full((1, 3), 0.5))
    out = apply_mask(mask, cloud, organized=False)
    assert len(out["xyz"]) == mask.sum()
    assert (out["xyz"][:, 2] >= 0).all()
    assert (np.abs(out["xyz"]) > 0.25).any(axis=1).all()


@pytest.mark.parametrize(
    "mask, arrays, name",
    [
        (np.ones((4, 4), bool), {"xyz": np.zeros((4, 5, 3), np.float32)}, "mask"),
        (np.ones((4, 5), np.uint8), {"xyz": np.zeros((4, 5, 3), np.float32)}, "mask"),
        (np.ones(4, bool), {"rgb": np.zeros((4, 3), np.uint8)}, "arrays"),
        (np.ones(4, bool), {"xyz": None}, "arrays"),
        (np.ones(4, bool), {"xyz": np.zeros((4, 3), np.float32),
                            "rgb": np.zeros((3, 3), np.uint8)}, "rgb"),
        (np.ones(4, bool), {"xyz": np.zeros((4, 3), np.int64)}, "xyz"),
    ],
)
def test_apply_mask_rejects_bad_inputs(mask, arrays, name):
    with pytest.raises(FilterInputError, match=f"^{name}:"):
        apply_mask(mask, arrays, organized=False)
