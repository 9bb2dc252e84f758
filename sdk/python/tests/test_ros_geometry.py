"""geometry_msgs Pose, PoseStamped, PoseArray, Transform and TransformStamped ↔ Pose and
Transform (issue 11): exact round trips through the serialised bytes of both families."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from brass import Pose, Transform, ValidationError
from brass.ros import (
    RosFormat,
    deserialize,
    pose_from_ros,
    pose_to_ros,
    poses_from_ros,
    poses_to_ros,
    serialize,
    transform_from_ros,
    transform_to_ros,
)

FORMATS = list(RosFormat)
HALF = math.sqrt(0.5)
POSE = Pose(position=[1.25, -2.0, 0.1 + 0.2], orientation=[0.0, 0.0, HALF, HALF],
            frame="map")
TRANSFORM = Transform(translation=[0.1, 0.2, 0.3], rotation=[HALF, 0.0, 0.0, HALF],
                      parent_frame="base_link", child_frame="camera_link")


def through_bytes(message: Any, fmt: RosFormat) -> Any:
    raw = serialize(message, fmt)
    back = deserialize(raw, message.__msgtype__, fmt, "message")
    assert serialize(back, fmt) == raw
    return back


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_pose_stamped_round_trips_exactly(fmt: RosFormat) -> None:
    message = through_bytes(pose_to_ros(POSE, fmt, stamp_ns=1_500_000_000), fmt)
    assert message.__msgtype__ == "geometry_msgs/msg/PoseStamped"
    assert message.header.frame_id == "map" and message.header.stamp.sec == 1
    back = pose_from_ros(message)
    assert back == POSE
    assert back.position[2] == 0.1 + 0.2  # float64 all the way, not rounded


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_bare_pose_drops_only_the_frame(fmt: RosFormat) -> None:
    message = through_bytes(pose_to_ros(POSE, fmt, stamped=False), fmt)
    assert message.__msgtype__ == "geometry_msgs/msg/Pose"
    assert pose_from_ros(message) == Pose(POSE.position, POSE.orientation, "")


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_pose_array_round_trips_exactly(fmt: RosFormat) -> None:
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(5, 4))
    poses = [Pose(rng.normal(size=3), q / np.linalg.norm(q), "map") for q in quats]
    message = through_bytes(poses_to_ros(poses, fmt, stamp_ns=42), fmt)
    assert len(message.poses) == 5
    assert poses_from_ros(message) == poses
    assert poses_from_ros(through_bytes(poses_to_ros([], fmt), fmt)) == []


def test_pose_array_needs_one_frame() -> None:
    with pytest.raises(ValidationError, match=r"one frame, but the poses are in \['a', 'b'\]"):
        poses_to_ros([Pose(frame="a"), Pose(frame="b")])
    assert poses_to_ros([Pose(frame="a"), Pose(frame="b")], frame="a").header.frame_id == "a"


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_transform_stamped_round_trips_exactly(fmt: RosFormat) -> None:
    message = through_bytes(transform_to_ros(TRANSFORM, fmt, stamp_ns=7), fmt)
    assert message.child_frame_id == "camera_link"
    assert transform_from_ros(message) == TRANSFORM
    bare = through_bytes(transform_to_ros(TRANSFORM, fmt, stamped=False), fmt)
    assert transform_from_ros(bare) == Transform(TRANSFORM.translation, TRANSFORM.rotation)


def test_a_quaternion_that_is_not_unit_names_the_field() -> None:
    message = pose_to_ros(POSE)
    message.pose.orientation.w = 0.0
    message.pose.orientation.z = 0.0  # the all-zero default of an unset message
    with pytest.raises(ValidationError) as caught:
        pose_from_ros(message, "input 'pose'")
    assert "input 'pose'.pose.orientation" in caught.value.message
    assert "unit quaternion" in caught.value.message
    array = poses_to_ros([POSE, POSE])
    array.poses[1].orientation.x = 3.0
    with pytest.raises(ValidationError, match=r"PoseArray.poses\[1\].orientation"):
        poses_from_ros(array)
