"""Services the ROS interop tests load into a running platform (workers import this module
from ``tests/``). They are ordinary Brass services: nothing in them knows about ROS."""

from __future__ import annotations

import numpy as np

from brass import (
    CameraIntrinsics,
    DepthImage,
    Float,
    Image,
    Int,
    PointCloud,
    Pose,
    Service,
    String,
    Transform,
    Vector,
    input,
    output,
)


def centroid(cloud: PointCloud) -> tuple[np.ndarray, int]:
    """The mean of the finite points (float64) and how many there are."""
    points = cloud.xyz.reshape(-1, 3)
    finite = points[np.isfinite(points).all(axis=1)]
    return finite.astype(np.float64).mean(axis=0), len(finite)


class RosDetector(Service):
    """A stand-in detector whose answers the tests can predict from the input."""

    version = "1.0.0"

    @input(PointCloud, "point_cloud")
    @output(Pose[...], "poses")
    @output(String[...], "labels")
    def detect_objects(self, point_cloud: PointCloud) -> tuple[list[Pose], list[str]]:
        """One 'object' at the centroid of the finite points, labelled with their count."""
        position, count = centroid(point_cloud)
        return [Pose(position, (0.0, 0.0, 0.0, 1.0), point_cloud.frame)], [f"{count} points"]

    @input(PointCloud, "point_cloud")
    @output(PointCloud, "point_cloud")
    def echo_cloud(self, point_cloud: PointCloud) -> PointCloud:
        return point_cloud

    @input(PointCloud, "point_cloud")
    @input(Float, "scale")
    @output(PointCloud, "point_cloud")
    @output(Int, "points")
    def scale_cloud(self, point_cloud: PointCloud, scale: float) -> tuple[PointCloud, int]:
        scaled = PointCloud(xyz=point_cloud.xyz * np.float32(scale), rgb=point_cloud.rgb,
                            frame=point_cloud.frame)
        return scaled, len(point_cloud)

    @input(Image, "image")
    @output(Image, "image")
    @output(Vector, "mean")
    def echo_image(self, image: Image) -> tuple[Image, np.ndarray]:
        return image, image.data.reshape(-1, image.data.shape[2]).mean(axis=0)

    @input(DepthImage, "depth")
    @output(Float, "median")
    @output(DepthImage, "depth")
    def depth_median(self, depth: DepthImage) -> tuple[float, DepthImage]:
        return float(np.nanmedian(depth.data)), depth

    @input(CameraIntrinsics, "intrinsics")
    @output(Float, "horizontal_fov")
    @output(CameraIntrinsics, "intrinsics")
    def field_of_view(self, intrinsics: CameraIntrinsics) -> tuple[float, CameraIntrinsics]:
        return float(2 * np.arctan(intrinsics.width / (2 * intrinsics.fx))), intrinsics

    @input(Pose, "pose")
    @input(Transform, "transform")
    @output(Pose, "pose")
    def transform_pose(self, pose: Pose, transform: Transform) -> Pose:
        """``pose`` (in the transform's child frame) expressed in its parent frame."""
        moved = transform.matrix() @ pose.matrix()
        return Pose(moved[:3, 3], _quaternion(moved[:3, :3]), transform.parent_frame)


def _quaternion(rotation: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a rotation matrix (the tests use rotations about z only)."""
    angle = np.arctan2(rotation[1, 0], rotation[0, 0])
    return np.array([0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)])
