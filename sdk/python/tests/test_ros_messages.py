"""The serialised form of a ROS message in a Brass body, type names, the conversion table
and the public names of ``brass.ros`` (issue 11)."""

from __future__ import annotations

import numpy as np
import pytest

import brass.ros
from brass import BadRequest, Image, PointCloud, Pose, ValidationError
from brass._codec import decode_binary, decode_verbose, encode_binary, encode_verbose
from brass.ros import (
    CONVERSIONS,
    RosFormat,
    RosMessage,
    brass_from_ros,
    deserialize,
    from_ros,
    ros_from_brass,
    to_ros,
)
from brass.ros._messages import normalize_type


def test_public_names_are_sorted_and_complete() -> None:
    assert brass.ros.__all__ == sorted(brass.ros.__all__)
    assert all(hasattr(brass.ros, name) for name in brass.ros.__all__)


@pytest.mark.parametrize("name,expected", [
    ("sensor_msgs/PointCloud2", "sensor_msgs/msg/PointCloud2"),
    ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/PointCloud2"),
    (" geometry_msgs/PoseArray ", "geometry_msgs/msg/PoseArray"),
])
def test_both_spellings_of_a_type_name(name: str, expected: str) -> None:
    assert normalize_type(name, "type") == expected


@pytest.mark.parametrize("name", ["PointCloud2", "a/b/c/d", "sensor_msgs/srv/X", "", 3])
def test_bad_type_names_are_bad_requests(name: object) -> None:
    with pytest.raises(BadRequest, match="^where: "):
        normalize_type(name, "where")


@pytest.mark.parametrize("codec", ["binary", "verbose"])
@pytest.mark.parametrize("fmt", list(RosFormat), ids=lambda f: f.value)
def test_a_ros_value_crosses_both_codecs(codec: str, fmt: RosFormat) -> None:
    pose = Pose([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0], "map")
    message = ros_from_brass(pose, "Pose", fmt, stamp_ns=10)
    encode, decode = {"binary": (encode_binary, decode_binary),
                      "verbose": (encode_verbose, decode_verbose)}[codec]
    back = RosMessage.from_wire(decode(encode(message.to_wire())), "input 'pose'")
    assert back.type == "geometry_msgs/msg/PoseStamped" and back.format is fmt
    value, stamp = brass_from_ros(back, "Pose", "input 'pose'")
    assert value == pose and stamp == 10


def test_data_may_be_a_uint8_array_carried_out_of_band() -> None:
    raw = ros_from_brass(Pose(), "Pose", RosFormat.CDR).data
    tree = {"ros": {"type": "geometry_msgs/PoseStamped", "format": "cdr",
                    "data": np.frombuffer(raw, np.uint8)}}
    message = RosMessage.from_wire(decode_binary(encode_binary(tree)), "x")
    assert brass_from_ros(message, "Pose", "x")[0] == Pose()


@pytest.mark.parametrize("tree,error,text", [
    ({"ros": {"type": "geometry_msgs/msg/Pose", "format": "cdr"}}, BadRequest, "missing"),
    ({"ros": {"type": "geometry_msgs/msg/Pose", "format": "xml", "data": b""}}, BadRequest,
     "format 'xml' is unknown"),
    ({"ros": {"type": "geometry_msgs/msg/Pose", "format": "cdr", "data": "text"}},
     ValidationError, "must be bytes"),
    ({"ros": {"type": "my_msgs/msg/Thing", "format": "cdr", "data": b"\0\1\0\0"}},
     ValidationError, "a my_msgs/msg/Thing message cannot be read as Pose"),
    ({"ros": {"type": "sensor_msgs/msg/Image", "format": "cdr", "data": b"\0\1\0\0"}},
     ValidationError, "cannot be read as Pose"),
    ({"ros": {"type": "geometry_msgs/msg/Pose", "format": "cdr", "data": b"\0\1\0\0abc"}},
     BadRequest, "7 bytes are not a whole cdr geometry_msgs/msg/Pose message"),
])
def test_bad_ros_values_name_the_input(tree: dict[str, object], error: type[Exception],
                                       text: str) -> None:
    with pytest.raises(error) as caught:
        brass_from_ros(RosMessage.from_wire(tree, "input 'pose'"), "Pose", "input 'pose'")
    assert "input 'pose'" in str(caught.value) and text in str(caught.value)


def test_types_the_type_store_does_not_know_are_refused() -> None:
    with pytest.raises(ValidationError, match="^x: message type 'my_msgs/msg/Thing' is not "):
        deserialize(b"\0\1\0\0", "my_msgs/Thing", RosFormat.CDR, "x")


def test_generic_conversions_pick_the_message_type_by_value() -> None:
    cloud = PointCloud(xyz=np.zeros((2, 3), np.float32), frame="f")
    assert to_ros(cloud).__msgtype__ == "sensor_msgs/msg/PointCloud2"
    assert to_ros([Pose(), Pose()]).__msgtype__ == "geometry_msgs/msg/PoseArray"
    assert to_ros(Pose(), ros_type="geometry_msgs/msg/Pose").__msgtype__ == \
        "geometry_msgs/msg/Pose"
    assert from_ros(to_ros(cloud, RosFormat.ROS1)) == cloud
    image = Image(np.zeros((2, 2, 3), np.uint8))
    assert to_ros(image, ros_type="sensor_msgs/msg/CompressedImage").format.startswith("rgb8")
    with pytest.raises(ValidationError, match="cannot be written as"):
        to_ros(image, ros_type="sensor_msgs/msg/PointCloud2")
    with pytest.raises(ValidationError, match="has no ROS form"):
        to_ros("text")


def test_every_conversion_writes_what_it_reads() -> None:
    for conversion in CONVERSIONS.values():
        assert conversion.default_ros_type in conversion.readers
        assert set(conversion.writers) <= set(conversion.readers)
