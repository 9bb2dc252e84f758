"""``geometry_msgs`` Pose, PoseStamped, PoseArray, Transform and TransformStamped ↔ ``Pose``,
``Pose[...]`` and ``Transform``.

Both sides hold float64, so values cross exactly. A ROS quaternion that is not a unit
quaternion (the all-zero default of an unset message, say) is a ``ValidationError`` naming
the field. Frames: a stamped message's ``header.frame_id`` is the Brass ``frame`` (a pose's)
or ``parent_frame`` (a transform's, with ``child_frame_id`` as ``child_frame``); the poses of
one PoseArray share its header's frame.
"""

from __future__ import annotations

from typing import Any

from .._exceptions import ValidationError
from .._types import Pose, Transform
from ._messages import RosFormat, build, header

POSE = "geometry_msgs/msg/Pose"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
TRANSFORM = "geometry_msgs/msg/Transform"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"


def _xyz(v: Any) -> list[float]:
    return [float(v.x), float(v.y), float(v.z)]


def _xyzw(q: Any) -> list[float]:
    return [float(q.x), float(q.y), float(q.z), float(q.w)]


def pose_from_ros(message: Any, where: str = "Pose") -> Pose:
    """The ``Pose`` of a Pose (frame "") or PoseStamped message."""
    head = getattr(message, "header", None)
    pose = message.pose if head is not None else message
    inner = f"{where}.pose" if head is not None else where
    return Pose.from_wire({"position": _xyz(pose.position),
                           "orientation": _xyzw(pose.orientation),
                           "frame": str(head.frame_id) if head is not None else ""}, inner)


def _pose_message(fmt: RosFormat, pose: Pose) -> Any:
    x, y, z = (float(c) for c in pose.position)
    qx, qy, qz, qw = (float(c) for c in pose.orientation)
    return build(fmt, POSE, position=build(fmt, "geometry_msgs/msg/Point", x=x, y=y, z=z),
                 orientation=build(fmt, "geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz,
                                   w=qw))


def pose_to_ros(pose: Pose, fmt: RosFormat = RosFormat.CDR, *, stamped: bool = True,
                stamp_ns: int = 0) -> Any:
    """A PoseStamped message of ``pose`` (or a bare Pose, which drops the frame)."""
    if not stamped:
        return _pose_message(fmt, pose)
    return build(fmt, POSE_STAMPED, header=header(fmt, pose.frame, stamp_ns),
                 pose=_pose_message(fmt, pose))


def poses_from_ros(message: Any, where: str = "PoseArray") -> list[Pose]:
    """The poses of a PoseArray message, each in the header's frame."""
    frame = str(message.header.frame_id)
    return [Pose.from_wire({"position": _xyz(p.position), "orientation": _xyzw(p.orientation),
                            "frame": frame}, f"{where}.poses[{i}]")
            for i, p in enumerate(message.poses)]


def poses_to_ros(poses: list[Pose], fmt: RosFormat = RosFormat.CDR, *, frame: str | None = None,
                 stamp_ns: int = 0) -> Any:
    """A PoseArray message of ``poses``, which must share one frame (or pass ``frame``)."""
    frames = sorted({p.frame for p in poses})
    if frame is None:
        if len(frames) > 1:
            raise ValidationError(f"poses: a PoseArray has one frame, but the poses are in "
                                  f"{frames}")
        frame = frames[0] if frames else ""
    return build(fmt, POSE_ARRAY, header=header(fmt, frame, stamp_ns),
                 poses=[_pose_message(fmt, p) for p in poses])


def transform_from_ros(message: Any, where: str = "Transform") -> Transform:
    """The ``Transform`` of a Transform (no frames) or TransformStamped message."""
    head = getattr(message, "header", None)
    transform = message.transform if head is not None else message
    inner = f"{where}.transform" if head is not None else where
    return Transform.from_wire({
        "translation": _xyz(transform.translation), "rotation": _xyzw(transform.rotation),
        "parent_frame": str(head.frame_id) if head is not None else "",
        "child_frame": str(message.child_frame_id) if head is not None else ""}, inner)


def transform_to_ros(transform: Transform, fmt: RosFormat = RosFormat.CDR, *,
                     stamped: bool = True, stamp_ns: int = 0) -> Any:
    """A TransformStamped message of ``transform`` (or a bare Transform, without frames)."""
    x, y, z = (float(c) for c in transform.translation)
    qx, qy, qz, qw = (float(c) for c in transform.rotation)
    bare = build(fmt, TRANSFORM, translation=build(fmt, "geometry_msgs/msg/Vector3", x=x, y=y,
                                                   z=z),
                 rotation=build(fmt, "geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))
    if not stamped:
        return bare
    return build(fmt, TRANSFORM_STAMPED, header=header(fmt, transform.parent_frame, stamp_ns),
                 child_frame_id=transform.child_frame, transform=bare)
