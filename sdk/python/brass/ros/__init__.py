"""ROS interop without a ROS installation: robots send the messages they already have.

Conversions between ROS messages (``rosbags`` message objects, or rclpy's, which have the
same fields) and Brass types, the serialised ``RosMessage`` form that travels in a call,
and ``replay_bag``, which calls a service for every message of a recorded topic and writes
the results to a new bag. Needs the ``ros`` extra: ``pip install 'brass[ros]'``.

    PointCloud2        ↔ PointCloud        point_cloud_from_ros / point_cloud_to_ros
    Image              ↔ Image             image_from_ros / image_to_ros
    Image (depth)      ↔ DepthImage        depth_image_from_ros / depth_image_to_ros
    CompressedImage    ↔ Image             compressed_image_from_ros / compressed_image_to_ros
    CameraInfo         ↔ CameraIntrinsics  intrinsics_from_ros / intrinsics_to_ros
    Pose, PoseStamped  ↔ Pose              pose_from_ros / pose_to_ros
    PoseArray          ↔ list of Pose      poses_from_ros / poses_to_ros
    Transform(Stamped) ↔ Transform         transform_from_ros / transform_to_ros
"""

try:
    import rosbags  # noqa: F401
except ImportError:  # pragma: no cover - depends on the installation
    raise ImportError("brass.ros needs the 'ros' extra: pip install 'brass[ros]'") from None

from ._bags import ReplayReport, replay_bag
from ._camera_info import intrinsics_from_ros, intrinsics_to_ros
from ._compressed_image import Compression, compressed_image_from_ros, compressed_image_to_ros
from ._conversions import (
    CONVERSIONS,
    Conversion,
    brass_from_ros,
    from_ros,
    ros_from_brass,
    to_ros,
)
from ._geometry import (
    pose_from_ros,
    pose_to_ros,
    poses_from_ros,
    poses_to_ros,
    transform_from_ros,
    transform_to_ros,
)
from ._image import depth_image_from_ros, depth_image_to_ros, image_from_ros, image_to_ros
from ._messages import RosFormat, RosMessage, deserialize, serialize, typestore
from ._pointcloud2 import PointFieldType, point_cloud_from_ros, point_cloud_to_ros

__all__ = [
    "CONVERSIONS",
    "Compression",
    "Conversion",
    "PointFieldType",
    "ReplayReport",
    "RosFormat",
    "RosMessage",
    "brass_from_ros",
    "compressed_image_from_ros",
    "compressed_image_to_ros",
    "depth_image_from_ros",
    "depth_image_to_ros",
    "deserialize",
    "from_ros",
    "image_from_ros",
    "image_to_ros",
    "intrinsics_from_ros",
    "intrinsics_to_ros",
    "point_cloud_from_ros",
    "point_cloud_to_ros",
    "pose_from_ros",
    "pose_to_ros",
    "poses_from_ros",
    "poses_to_ros",
    "replay_bag",
    "ros_from_brass",
    "serialize",
    "to_ros",
    "transform_from_ros",
    "transform_to_ros",
    "typestore",
]
