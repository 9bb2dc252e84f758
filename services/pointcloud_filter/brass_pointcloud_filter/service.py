"""The Brass wrapper of ``filters``: typed methods over ``PointCloud``.

In organized mode (the default for organized input) removed points become NaN and the H×W
layout and the camera intrinsics survive, so the output can go on to instance recognition
(contract 8 of DESIGN.md).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import numpy as np

from brass import (
    Bool,
    Float,
    Int,
    Matrix,
    PointCloud,
    Pose,
    Service,
    ValidationError,
    Vector,
    input,
    output,
)

from . import filters


@contextmanager
def _as_validation_errors() -> Iterator[None]:
    try:
        yield
    except filters.FilterInputError as exc:
        raise ValidationError(str(exc)) from None


def _masked(cloud: PointCloud, keep: np.ndarray, organized: bool) -> PointCloud:
    arrays = filters.apply_mask(keep, {"xyz": cloud.xyz, "rgb": cloud.rgb,
                                       "normals": cloud.normals}, organized)
    stays_organized = organized and cloud.organized
    return replace(cloud, xyz=arrays["xyz"], rgb=arrays["rgb"], normals=arrays["normals"],
                   intrinsics=cloud.intrinsics if stays_organized else None)


def _removed(cloud: PointCloud, keep: np.ndarray) -> int:
    valid = np.isfinite(cloud.xyz).all(axis=-1)
    return int(np.count_nonzero(valid & ~keep))


class PointCloudFilter(Service):
    """Point cloud filters a robot runs before recognition: crop to a workspace box, remove
    the points of its own body (the self-occlusion filter), voxel downsample, and remove
    statistical outliers."""

    version = "1.0.0"

    @input(PointCloud, "point_cloud")
    @input(Vector, "box_min", "corner of the axis-aligned box with the smallest x, y, z")
    @input(Vector, "box_max", "corner with the largest x, y, z")
    @input(Bool, "organized", "keep the H×W layout, removed points as NaN")
    @output(PointCloud, "point_cloud")
    @output(Int, "removed", "number of valid points removed")
    def crop(self, point_cloud: PointCloud, box_min: np.ndarray, box_max: np.ndarray,
             organized: bool) -> tuple[PointCloud, int]:
        """Keep the points inside an axis-aligned box."""
        with _as_validation_errors():
            keep = filters.crop_box_mask(point_cloud.xyz, box_min, box_max)
        return _masked(point_cloud, keep, organized), _removed(point_cloud, keep)

    @input(PointCloud, "point_cloud")
    @input(Pose[...], "link_poses", "pose of each robot link's box centre in the cloud's frame")
    @input(Matrix, "link_sizes", "K×3 edge lengths of the link boxes")
    @input(Float, "padding", "grow every box by this distance (m) on each side")
    @input(Bool, "organized", "keep the H×W layout, removed points as NaN")
    @output(PointCloud, "point_cloud")
    @output(Int, "removed", "number of valid points removed")
    def remove_robot(self, point_cloud: PointCloud, link_poses: list[Pose],
                     link_sizes: np.ndarray, padding: float,
                     organized: bool) -> tuple[PointCloud, int]:
        """The self-occlusion filter: remove points inside the robot's link boxes."""
        frames = {p.frame for p in link_poses if p.frame}
        if point_cloud.frame and frames - {point_cloud.frame}:
            raise ValidationError(f"input 'link_poses': frames {sorted(frames)} differ from "
                                  f"the cloud's frame {point_cloud.frame!r}")
        centers = np.array([p.position for p in link_poses]).reshape(-1, 3)
        rotations = np.array([p.orientation for p in link_poses]).reshape(-1, 4)
        with _as_validation_errors():
            keep = filters.oriented_boxes_mask(point_cloud.xyz, centers, rotations, link_sizes,
                                               padding)
        return _masked(point_cloud, keep, organized), _removed(point_cloud, keep)

    @input(PointCloud, "point_cloud")
    @input(Float, "voxel_size", "edge length of the voxels (m)")
    @output(PointCloud, "point_cloud", "one point per occupied voxel (unorganized)")
    def voxel_downsample(self, point_cloud: PointCloud, voxel_size: float) -> PointCloud:
        """Replace the points of each voxel by their centroid (colours and normals averaged)."""
        with _as_validation_errors():
            xyz, attributes = filters.voxel_downsample(
                point_cloud.xyz, voxel_size, {"rgb": point_cloud.rgb,
                                              "normals": point_cloud.normals})
        return PointCloud(xyz=xyz, rgb=attributes["rgb"], normals=attributes["normals"],
                          gravity=point_cloud.gravity, frame=point_cloud.frame)

    @input(PointCloud, "point_cloud")
    @input(Int, "k_neighbors", "neighbours per point (20 is typical)")
    @input(Float, "std_ratio", "remove points whose mean neighbour distance exceeds the mean "
           "by this many standard deviations (2.0 is typical)")
    @input(Bool, "organized", "keep the H×W layout, removed points as NaN")
    @output(PointCloud, "point_cloud")
    @output(Int, "removed", "number of valid points removed")
    def remove_outliers(self, point_cloud: PointCloud, k_neighbors: int, std_ratio: float,
                        organized: bool) -> tuple[PointCloud, int]:
        """Statistical outlier removal."""
        with _as_validation_errors():
            keep = filters.statistical_outlier_mask(point_cloud.xyz, k_neighbors, std_ratio)
        return _masked(point_cloud, keep, organized), _removed(point_cloud, keep)
