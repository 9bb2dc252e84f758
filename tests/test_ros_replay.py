"""``brass ros replay`` (issue 11, item 3): a recorded ROS 1 or ROS 2 bag goes through a
service on a real platform, and the results land in a new bag, in order, at the input's
times. The tests record their own small bags with rosbags."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from brass_ros_test_services import RosDetector
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2

from brass import NotFound, PointCloud, ValidationError
from brass.ros import (
    RosFormat,
    point_cloud_from_ros,
    point_cloud_to_ros,
    poses_from_ros,
    replay_bag,
    serialize,
    typestore,
)

TOPIC = "/camera/depth_registered/points"
T0 = 1_700_000_000_000_000_000
PERIOD = 33_000_000


@pytest.fixture(scope="module")
def detector(platform: Any) -> Any:
    platform.load(RosDetector, "test/ros_replay", replicas=2)
    return platform


def frames(count: int) -> list[PointCloud]:
    rng = np.random.default_rng(5)
    clouds = []
    for i in range(count):
        xyz = (rng.normal(size=(12, 16, 3)) + [i, 0, 2]).astype(np.float32)
        xyz[i % 12, :] = np.nan
        clouds.append(PointCloud(xyz=xyz, rgb=rng.integers(0, 256, (12, 16, 3), np.uint8),
                                 frame="camera_rgb_optical_frame"))
    return clouds


def record(path: Path, fmt: RosFormat, clouds: list[PointCloud],
           corrupt: int | None = None) -> Path:
    """A bag with one PointCloud2 per cloud on TOPIC (and an unrelated topic)."""
    store = typestore(fmt)
    writer: Any = Writer1(path) if fmt is RosFormat.ROS1 else Writer2(path, version=9)
    with writer:
        points = writer.add_connection(TOPIC, "sensor_msgs/msg/PointCloud2", typestore=store)
        other = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i, cloud in enumerate(clouds):
            stamp = T0 + i * PERIOD
            message = point_cloud_to_ros(cloud, fmt, stamp_ns=stamp)
            if i == corrupt:
                message.row_step -= 4  # declares less than its points need
            writer.write(points, stamp, serialize(message, fmt))
            text = store.types["std_msgs/msg/String"](data=f"hello {i}")
            writer.write(other, stamp + 1, serialize(text, fmt))
    return path


def read_back(path: Path) -> dict[str, list[tuple[int, Any]]]:
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([path]) as reader:
        for connection, stamp, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (stamp, reader.deserialize(raw, connection.msgtype)))
    return out


def centroid(cloud: PointCloud) -> np.ndarray:
    points = cloud.xyz.reshape(-1, 3)
    return points[np.isfinite(points).all(axis=1)].astype(np.float64).mean(axis=0)


@pytest.mark.parametrize("fmt", list(RosFormat), ids=lambda f: f.value)
def test_replay_writes_one_result_per_message_in_order(detector: Any, tmp_path: Path,
                                                       fmt: RosFormat) -> None:
    clouds = frames(9)
    bag = record(tmp_path / ("in.bag" if fmt is RosFormat.ROS1 else "in"), fmt, clouds)
    report = replay_bag(bag, TOPIC, "test/ros_replay", "detect_objects", concurrency=3,
                        gateway=detector.url, token=detector.token, progress=False)
    assert (report.messages, report.succeeded, report.failed) == (9, 9, 0), report.summary()
    expected_output = tmp_path / ("in.brass.bag" if fmt is RosFormat.ROS1 else "in.brass")
    assert report.output == expected_output
    assert report.topics == {"/brass/detect_objects/poses": "geometry_msgs/msg/PoseArray",
                             "/brass/detect_objects/labels": "std_msgs/msg/String"}
    written = read_back(report.output)
    assert sorted(written) == sorted(report.topics)
    poses, labels = written["/brass/detect_objects/poses"], written["/brass/detect_objects/labels"]
    assert [t for t, _ in poses] == [T0 + i * PERIOD for i in range(9)]  # input order and time
    for i, ((_, array), (_, label)) in enumerate(zip(poses, labels)):
        stamp = array.header.stamp.sec * 10**9 + array.header.stamp.nanosec
        assert stamp == T0 + i * PERIOD and array.header.frame_id == "camera_rgb_optical_frame"
        (pose,) = poses_from_ros(array)
        assert np.allclose(pose.position, centroid(clouds[i]), rtol=1e-6)
        assert json.loads(label.data) == [f"{12 * 16 - 16} points"]


def test_a_bad_message_fails_alone_and_the_cli_reports_it(detector: Any, tmp_path: Path) -> None:
    clouds = frames(5)
    bag = record(tmp_path / "in.bag", RosFormat.ROS1, clouds, corrupt=2)
    out = tmp_path / "results.bag"
    env = {**os.environ, "BRASS_URL": detector.url, "BRASS_TOKEN": detector.token}
    done = subprocess.run(
        [sys.executable, "-m", "brass._cli", "ros", "replay", str(bag), "--topic", TOPIC,
         "--service", "test/ros_replay@1.0", "--method", "echo_cloud", "-o", str(out),
         "--with-input", "--prefix", "/echo", "--concurrency", "2"],
        env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stderr
    assert "5 message(s) from /camera/depth_registered/points: 4 succeeded, 1 failed" in \
        done.stdout
    assert "message 2" in done.stdout and "row_step" in done.stdout
    assert "replay" in done.stderr  # the progress bar
    written = read_back(out)
    assert len(written[TOPIC]) == 5  # --with-input copies every input message
    echoed = written["/echo/point_cloud"]
    assert [t for t, _ in echoed] == [T0 + i * PERIOD for i in (0, 1, 3, 4)]
    for (_, message), i in zip(echoed, (0, 1, 3, 4)):
        assert point_cloud_from_ros(message) == clouds[i]


def test_other_inputs_and_limit(detector: Any, tmp_path: Path) -> None:
    bag = record(tmp_path / "in", RosFormat.CDR, frames(6))
    report = replay_bag(bag, TOPIC, "test/ros_replay", "scale_cloud", tmp_path / "out",
                        inputs={"scale": 0.5}, limit=4, gateway=detector.url,
                        token=detector.token, progress=False)
    assert (report.messages, report.succeeded) == (4, 4)
    written = read_back(report.output)
    assert [m.data for _, m in written["/brass/scale_cloud/points"]] == [192] * 4
    with pytest.raises(ValidationError, match=r"give the other inputs \['scale'\]"):
        replay_bag(bag, TOPIC, "test/ros_replay", "scale_cloud", tmp_path / "x",
                   gateway=detector.url, token=detector.token, progress=False)


def test_unknown_topics_and_unfit_inputs_are_named(detector: Any, tmp_path: Path) -> None:
    bag = record(tmp_path / "in.bag", RosFormat.ROS1, frames(1))
    with pytest.raises(NotFound, match=r"no topic '/points'; topics: \['/camera"):
        replay_bag(bag, "/points", "test/ros_replay", "detect_objects",
                   gateway=detector.url, token=detector.token, progress=False)
    with pytest.raises(ValidationError, match="0 input.s. can be read from std_msgs/msg/String"):
        replay_bag(bag, "/chatter", "test/ros_replay", "detect_objects",
                   gateway=detector.url, token=detector.token, progress=False)
    with pytest.raises(NotFound, match="no method 'detect'"):
        replay_bag(bag, TOPIC, "test/ros_replay", "detect", gateway=detector.url,
                   token=detector.token, progress=False)
