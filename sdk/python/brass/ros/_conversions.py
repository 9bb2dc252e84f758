"""Which ROS messages stand for which Brass types, in one table.

Each ``Conversion`` names a Brass type, the ROS message types that may be given for it (the
first is the one written by default) and the two directions. The gateway uses the table to
accept ROS messages as inputs and answer in ROS messages; the bag replay uses it to pick the
input a topic feeds and the topic type of each output. Scalars (String, Int, ...) have no
entry: their values stay plain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .._exceptions import ValidationError
from .._types import Pose
from ._camera_info import CAMERA_INFO, intrinsics_from_ros, intrinsics_to_ros
from ._compressed_image import (
    COMPRESSED_IMAGE,
    compressed_image_from_ros,
    compressed_image_to_ros,
)
from ._geometry import (
    POSE,
    POSE_ARRAY,
    POSE_STAMPED,
    TRANSFORM,
    TRANSFORM_STAMPED,
    pose_from_ros,
    pose_to_ros,
    poses_from_ros,
    poses_to_ros,
    transform_from_ros,
    transform_to_ros,
)
from ._image import IMAGE, depth_image_from_ros, depth_image_to_ros, image_from_ros, image_to_ros
from ._messages import RosFormat, RosMessage, stamp_of, type_name_of
from ._pointcloud2 import POINTCLOUD2, point_cloud_from_ros, point_cloud_to_ros

FromRos = Callable[[Any, str], Any]            # (message, where) -> Brass value
ToRos = Callable[[Any, RosFormat, int], Any]   # (value, format, stamp_ns) -> message


@dataclass(frozen=True)
class Conversion:
    """The ROS forms of one Brass type: ``readers`` by ROS type (first: the default) and
    ``writers`` by ROS type."""

    brass_type: str
    readers: dict[str, FromRos]
    writers: dict[str, ToRos]

    @property
    def default_ros_type(self) -> str:
        return next(iter(self.writers))

    def ros_types(self) -> list[str]:
        return list(self.readers)


CONVERSIONS: dict[str, Conversion] = {c.brass_type: c for c in (
    Conversion("PointCloud", {POINTCLOUD2: point_cloud_from_ros},
               {POINTCLOUD2: lambda v, f, s: point_cloud_to_ros(v, f, stamp_ns=s)}),
    Conversion("Image", {IMAGE: image_from_ros, COMPRESSED_IMAGE: compressed_image_from_ros},
               {IMAGE: lambda v, f, s: image_to_ros(v, f, stamp_ns=s),
                COMPRESSED_IMAGE: lambda v, f, s: compressed_image_to_ros(v, f, stamp_ns=s)}),
    Conversion("DepthImage", {IMAGE: depth_image_from_ros},
               {IMAGE: lambda v, f, s: depth_image_to_ros(v, f, stamp_ns=s)}),
    Conversion("CameraIntrinsics", {CAMERA_INFO: intrinsics_from_ros},
               {CAMERA_INFO: lambda v, f, s: intrinsics_to_ros(v, f, stamp_ns=s)}),
    Conversion("Pose", {POSE_STAMPED: pose_from_ros, POSE: pose_from_ros},
               {POSE_STAMPED: lambda v, f, s: pose_to_ros(v, f, stamp_ns=s),
                POSE: lambda v, f, s: pose_to_ros(v, f, stamped=False)}),
    Conversion("Pose[...]", {POSE_ARRAY: poses_from_ros},
               {POSE_ARRAY: lambda v, f, s: poses_to_ros(v, f, stamp_ns=s)}),
    Conversion("Transform", {TRANSFORM_STAMPED: transform_from_ros,
                             TRANSFORM: transform_from_ros},
               {TRANSFORM_STAMPED: lambda v, f, s: transform_to_ros(v, f, stamp_ns=s),
                TRANSFORM: lambda v, f, s: transform_to_ros(v, f, stamped=False)}),
)}


def conversion_for(brass_type: str, where: str) -> Conversion:
    """The conversion of a Brass type, or a ``ValidationError`` naming ``where``."""
    found = CONVERSIONS.get(brass_type)
    if found is None:
        raise ValidationError(f"{where}: {brass_type} has no ROS form; types with one: "
                              f"{sorted(CONVERSIONS)}")
    return found


def reader_for(brass_type: str, ros_type: str, where: str) -> FromRos:
    conversion = conversion_for(brass_type, where)
    if ros_type not in conversion.readers:
        raise ValidationError(f"{where}: a {ros_type} message cannot be read as "
                              f"{brass_type}; send one of {conversion.ros_types()}")
    return conversion.readers[ros_type]


def writer_for(brass_type: str, ros_type: str | None, where: str) -> tuple[str, ToRos]:
    conversion = conversion_for(brass_type, where)
    ros_type = ros_type or conversion.default_ros_type
    if ros_type not in conversion.writers:
        raise ValidationError(f"{where}: {brass_type} cannot be written as {ros_type}; "
                              f"choose one of {list(conversion.writers)}")
    return ros_type, conversion.writers[ros_type]


def brass_from_ros(message: RosMessage, brass_type: str, where: str) -> tuple[Any, int | None]:
    """The Brass value of a serialised message given for a ``brass_type`` input, and the
    message's header stamp (None without a header)."""
    read = reader_for(brass_type, message.type, where)
    decoded = message.decode(where)
    return read(decoded, where), stamp_of(decoded)


def ros_from_brass(value: Any, brass_type: str, fmt: RosFormat, *, ros_type: str | None = None,
                   stamp_ns: int = 0, where: str = "value") -> RosMessage:
    """``value`` (of ``brass_type``) serialised as ``ros_type`` (default: the type's first)."""
    _, write = writer_for(brass_type, ros_type, where)
    return RosMessage.encode(write(value, fmt, stamp_ns), fmt)


def from_ros(message: Any, where: str = "message") -> Any:
    """The Brass value of a message object (rosbags' or rclpy's), by its type: PointCloud2 →
    PointCloud, Image → Image, CompressedImage → Image, CameraInfo → CameraIntrinsics,
    Pose(Stamped) → Pose, PoseArray → list of Pose, Transform(Stamped) → Transform. (Read a
    depth Image with ``depth_image_from_ros``.)"""
    type_name = type_name_of(message)
    for conversion in CONVERSIONS.values():
        if type_name in conversion.readers and conversion.brass_type != "DepthImage":
            return conversion.readers[type_name](message, where)
    readable = sorted({t for c in CONVERSIONS.values() for t in c.readers})
    raise ValidationError(f"{where}: {type_name} has no Brass form; readable types: {readable}")



def to_ros(value: Any, fmt: RosFormat = RosFormat.CDR, *, ros_type: str | None = None,
           stamp_ns: int = 0) -> Any:
    """A message object of ``fmt``'s family for a Brass value, by its type (a list of poses
    is a PoseArray); ``ros_type`` picks another form (``geometry_msgs/msg/Pose``,
    ``sensor_msgs/msg/CompressedImage``, ...)."""
    brass_type = _brass_type_of(value)
    _, write = writer_for(brass_type, ros_type, "value")
    return write(value, fmt, stamp_ns)


def _brass_type_of(value: Any) -> str:
    if isinstance(value, list) and all(isinstance(v, Pose) for v in value):
        return "Pose[...]"
    name = str(getattr(type(value), "type_name", ""))
    if name not in CONVERSIONS:
        raise ValidationError(f"value: {type(value).__name__} has no ROS form; types with one: "
                              f"{sorted(CONVERSIONS)}")
    return name
