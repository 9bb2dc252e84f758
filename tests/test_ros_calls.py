"""ROS message bodies through a real platform (issue 11, item 2): a robot posts serialised
messages as they come from its drivers and is answered in ROS messages; bad messages are
400/422 naming the field, and the service never sees them."""

from __future__ import annotations

import json
from typing import Any

import msgpack
import numpy as np
import pytest
from brass_ros_test_services import RosDetector

from brass import CameraIntrinsics, DepthImage, Image, PointCloud, Pose, Transform
from brass._codec import decode_binary, encode_binary
from brass.ros import (
    RosFormat,
    depth_image_to_ros,
    deserialize,
    image_to_ros,
    intrinsics_to_ros,
    point_cloud_from_ros,
    point_cloud_to_ros,
    pose_to_ros,
    poses_from_ros,
    serialize,
    transform_to_ros,
)

CDR = "application/x-ros2-cdr"
ROS1 = "application/x-ros1"
MSGPACK = "application/x-brass-msgpack"
PATH = "/v1/services/test/ros_detector/1.0.0"
STAMP = 1_700_000_000_123_456_789


@pytest.fixture(scope="module")
def detector(platform: Any) -> Any:
    platform.load(RosDetector, "test/ros_detector")
    with platform.http() as http:
        yield http


def camera_cloud(h: int = 24, w: int = 32, seed: int = 0) -> PointCloud:
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(h, w, 3)).astype(np.float32)
    xyz[0, :4] = np.nan
    return PointCloud(xyz=xyz, rgb=rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
                      frame="camera_depth_optical_frame")


def cloud_bytes(cloud: PointCloud, fmt: RosFormat = RosFormat.CDR) -> bytes:
    return serialize(point_cloud_to_ros(cloud, fmt, stamp_ns=STAMP), fmt)


def expected_centroid(cloud: PointCloud) -> np.ndarray:
    points = cloud.xyz.reshape(-1, 3)
    return points[np.isfinite(points).all(axis=1)].astype(np.float64).mean(axis=0)


def error_of(response: Any) -> dict[str, Any]:
    """The error of a reply, in whichever encoding the gateway chose from Accept."""
    if response.headers["content-type"].startswith(MSGPACK):
        return dict(decode_binary(response.content)["error"])
    return dict(response.json()["error"])


# ---------------------------------------------------------------- message bodies


def test_a_cdr_body_is_answered_in_ros_messages_inside_msgpack(detector: Any) -> None:
    cloud = camera_cloud()
    response = detector.post(f"{PATH}/detect_objects", content=cloud_bytes(cloud), headers={
        "content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2"})
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == f"{MSGPACK}; ros=cdr"
    outputs = decode_binary(response.content)["outputs"]
    assert outputs["labels"] == [f"{24 * 32 - 4} points"]
    ros = outputs["poses"]["ros"]
    assert (ros["type"], ros["format"]) == ("geometry_msgs/msg/PoseArray", "cdr")
    message = deserialize(ros["data"], ros["type"], RosFormat.CDR, "poses")
    assert message.header.frame_id == "camera_depth_optical_frame"
    stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
    assert stamp == STAMP  # the reply carries the sensor's time
    (pose,) = poses_from_ros(message)
    assert np.allclose(pose.position, expected_centroid(cloud), rtol=1e-6)


def test_a_ros1_body_with_a_raw_reply(detector: Any) -> None:
    cloud = camera_cloud(seed=1)
    response = detector.post(f"{PATH}/detect_objects",
                             content=cloud_bytes(cloud, RosFormat.ROS1), headers={
        "content-type": f"{ROS1}; type=sensor_msgs/PointCloud2",
        "accept": f"{ROS1}; output=poses"})
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == \
        f"{ROS1}; type=geometry_msgs/msg/PoseArray; output=poses"
    meta = json.loads(response.headers["x-brass-meta"])
    assert meta["request_id"] == response.headers["x-request-id"]
    message = deserialize(response.content, "geometry_msgs/PoseArray", RosFormat.ROS1, "reply")
    assert np.allclose(poses_from_ros(message)[0].position, expected_centroid(cloud), rtol=1e-6)


def test_a_cloud_comes_back_byte_for_byte(detector: Any) -> None:
    """PointCloud2 → gateway → worker → gateway → PointCloud2 is exact on the wire."""
    sent = cloud_bytes(camera_cloud(48, 64, seed=2))  # over 64 KiB: travels out of band
    response = detector.post(f"{PATH}/echo_cloud", content=sent, headers={
        "content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2", "accept": CDR})
    assert response.status_code == 200, response.text
    assert response.content == sent


def test_other_inputs_ride_in_a_header(detector: Any) -> None:
    cloud = camera_cloud(seed=3)
    response = detector.post(f"{PATH}/scale_cloud", content=cloud_bytes(cloud), headers={
        "content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2; input=point_cloud",
        "x-brass-inputs": json.dumps({"scale": 2.0}),
        "accept": f"{CDR}; output=point_cloud"})
    assert response.status_code == 200, response.text
    scaled = point_cloud_from_ros(deserialize(response.content, "sensor_msgs/msg/PointCloud2",
                                              RosFormat.CDR, "reply"))
    assert np.array_equal(scaled.xyz, cloud.xyz * np.float32(2), equal_nan=True)
    assert np.array_equal(scaled.rgb, cloud.rgb)


def test_a_plain_accept_gets_plain_brass_outputs(detector: Any) -> None:
    response = detector.post(f"{PATH}/scale_cloud", content=cloud_bytes(camera_cloud()),
                             headers={"content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2",
                                      "x-brass-inputs": '{"scale": 1.0}',
                                      "accept": "application/json"})
    assert response.status_code == 200, response.text
    outputs = response.json()["outputs"]
    assert outputs["points"] == 24 * 32 and outputs["point_cloud"]["xyz"]["shape"] == [24, 32, 3]


# ---------------------------------------------------------------- ROS values in a map


def ros_value(message: Any, fmt: RosFormat = RosFormat.CDR) -> dict[str, Any]:
    return {"ros": {"type": message.__msgtype__, "format": fmt.value,
                    "data": serialize(message, fmt)}}


def test_ros_values_inside_a_msgpack_body(detector: Any) -> None:
    pose = Pose([1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], "camera")
    transform = Transform([0.0, 0.0, 1.0], [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], "base",
                          "camera")
    body = {"inputs": {"pose": ros_value(pose_to_ros(pose, stamp_ns=STAMP)),
                       "transform": ros_value(transform_to_ros(transform))}}
    response = detector.post(f"{PATH}/transform_pose", content=encode_binary(body), headers={
        "content-type": MSGPACK, "accept": f"{MSGPACK}; ros=ros1"})
    assert response.status_code == 200, response.text
    ros = decode_binary(response.content)["outputs"]["pose"]["ros"]
    assert (ros["type"], ros["format"]) == ("geometry_msgs/msg/PoseStamped", "ros1")
    message = deserialize(ros["data"], ros["type"], RosFormat.ROS1, "pose")
    assert message.header.frame_id == "base"
    assert message.header.stamp.sec * 10**9 + message.header.stamp.nanosec == STAMP
    position = message.pose.position
    assert np.allclose([position.x, position.y, position.z], [0.0, 1.0, 1.0])


def test_ros_values_inside_a_json_body(detector: Any) -> None:
    import base64

    intrinsics = CameraIntrinsics(640, 480, 525.0, 525.0, 319.5, 239.5, (0.1, 0, 0, 0, 0))
    raw = serialize(intrinsics_to_ros(intrinsics), RosFormat.CDR)
    body = {"inputs": {"intrinsics": {"ros": {
        "type": "sensor_msgs/CameraInfo", "format": "cdr",
        "data": {"base64": base64.b64encode(raw).decode()}}}}}
    response = detector.post(f"{PATH}/field_of_view", json=body,
                             headers={"accept": "application/json; ros=cdr"})
    assert response.status_code == 200, response.text
    outputs = response.json()["outputs"]
    assert outputs["horizontal_fov"] == pytest.approx(2 * np.arctan(640 / 1050))
    ros = outputs["intrinsics"]["ros"]
    assert ros["type"] == "sensor_msgs/msg/CameraInfo"
    assert base64.b64decode(ros["data"]["base64"]) == raw


def test_images_and_depth_as_messages(detector: Any) -> None:
    rng = np.random.default_rng(4)
    image = Image(rng.integers(0, 256, (12, 16, 3), dtype=np.uint8), "rgb8")
    response = detector.post(f"{PATH}/echo_image",
                             content=serialize(image_to_ros(image), RosFormat.CDR), headers={
        "content-type": f"{CDR}; type=sensor_msgs/msg/Image",
        "accept": f"{CDR}; output=image; type=sensor_msgs/msg/CompressedImage"})
    assert response.status_code == 200, response.text
    from brass.ros import compressed_image_from_ros

    compressed = deserialize(response.content, "sensor_msgs/msg/CompressedImage", RosFormat.CDR,
                             "reply")
    assert compressed.format.startswith("rgb8; png")
    assert compressed_image_from_ros(compressed) == image  # PNG: exact

    millimetres = rng.integers(300, 4000, (10, 12)).astype(np.uint16)
    depth = DepthImage(millimetres.astype(np.float32) / 1000)
    message = depth_image_to_ros(depth, encoding="16UC1")
    response = detector.post(f"{PATH}/depth_median", content=serialize(message, RosFormat.CDR),
                             headers={"content-type": f"{CDR}; type=sensor_msgs/msg/Image",
                                      "accept": "application/json"})
    assert response.status_code == 200, response.text
    assert response.json()["outputs"]["median"] == pytest.approx(
        float(np.median(millimetres)) / 1000, rel=1e-6)


# ---------------------------------------------------------------- bad input


def post_cloud_message(detector: Any, message: Any) -> Any:
    return detector.post(f"{PATH}/detect_objects", content=serialize(message, RosFormat.CDR),
                         headers={"content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2"})


def test_a_truncated_cdr_buffer_is_a_400_naming_the_input(detector: Any) -> None:
    raw = cloud_bytes(camera_cloud())
    response = detector.post(f"{PATH}/detect_objects", content=raw[:len(raw) // 2], headers={
        "content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2"})
    assert response.status_code == 400
    message = error_of(response)["message"]
    assert message.startswith(f"input 'point_cloud': {len(raw) // 2} bytes are not a whole "
                              "cdr sensor_msgs/msg/PointCloud2 message (truncated: field "
                              "'data' needs")


@pytest.mark.parametrize("change,status,named", [
    ({"row_step": 10}, 422, "input 'point_cloud'.row_step"),
    ({"point_step": 12}, 422, "input 'point_cloud'.fields[3] ('rgb').offset"),
    ({"height": 25}, 422, "input 'point_cloud'.data"),
], ids=["row_step", "point_step", "height"])
def test_a_cloud_whose_layout_does_not_match_its_data_is_a_422(
        detector: Any, change: dict[str, int], status: int, named: str) -> None:
    message = point_cloud_to_ros(camera_cloud())
    for name, value in change.items():
        setattr(message, name, value)
    response = post_cloud_message(detector, message)
    assert response.status_code == status
    assert named in error_of(response)["message"]


def test_an_unknown_image_encoding_is_a_422(detector: Any) -> None:
    message = image_to_ros(Image(np.zeros((4, 4, 3), np.uint8), "rgb8"))
    message.encoding = "yuv422_yuy2"
    response = detector.post(f"{PATH}/echo_image", content=serialize(message, RosFormat.CDR),
                             headers={"content-type": f"{CDR}; type=sensor_msgs/msg/Image"})
    assert response.status_code == 422
    assert "input 'image'.encoding: 'yuv422_yuy2'" in error_of(response)["message"]


@pytest.mark.parametrize("headers,status,text", [
    ({"content-type": CDR}, 400, "name the message type"),
    ({"content-type": f"{CDR}; type=sensor_msgs/msg/Image"}, 400,
     "0 input(s) of method 'detect_objects' can be read from sensor_msgs/msg/Image"),
    ({"content-type": f"{CDR}; type=sensor_msgs/msg/Image; input=point_cloud"}, 422,
     "a sensor_msgs/msg/Image message cannot be read as PointCloud"),
    ({"content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2; input=cloud"}, 422,
     "input='cloud'"),
    ({"content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2", "accept": CDR}, 400,
     "has outputs ['poses', 'labels']"),
    ({"content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2",
      "accept": f"{CDR}; output=labels"}, 422, "String[...] has no ROS form"),
    ({"content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2",
      "accept": f"{MSGPACK}; ros=yaml"}, 400, "ROS format 'yaml' is unknown"),
], ids=["no-type", "no-input-fits", "wrong-type", "unknown-input", "ambiguous-output",
        "output-without-ros-form", "unknown-format"])
def test_unusable_media_types_are_refused_before_the_call(
        detector: Any, headers: dict[str, str], status: int, text: str) -> None:
    response = detector.post(f"{PATH}/detect_objects", content=cloud_bytes(camera_cloud()),
                             headers=headers)
    assert response.status_code == status, response.text
    assert text in error_of(response)["message"]


def test_a_broken_ros_value_in_msgpack_is_refused(detector: Any) -> None:
    body = {"inputs": {"point_cloud": {"ros": {"type": "sensor_msgs/msg/PointCloud2",
                                               "format": "cdr", "data": b"\x00\x01\x00\x00"}}}}
    response = detector.post(f"{PATH}/detect_objects", content=msgpack.packb(body),
                             headers={"content-type": MSGPACK, "accept": "application/json"})
    assert response.status_code == 400
    assert "input 'point_cloud'" in error_of(response)["message"]


def test_json_inputs_are_never_taken_for_ros_values(platform: Any) -> None:
    from brass_test_services import Echo

    platform.load(Echo, "test/echo_for_ros")
    with platform.http() as http:
        value = {"ros": {"type": "not/a/type", "format": "?", "data": 1}}
        response = http.post("/v1/services/test/echo_for_ros/1.0.0/echo",
                             json={"inputs": {"value": value}})
    assert response.status_code == 200, response.text
    assert response.json()["outputs"]["value"] == value


# ---------------------------------------------------------------- the README's ROS 2 node


def test_the_example_ros2_nodes_caller_against_the_platform(detector: Any,
                                                            platform: Any) -> None:
    """The node's HTTP half, with the CDR bytes rclpy would hand it (rosbags serialises
    PointCloud2 to the same bytes)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "examples" / "ros2_node" / "brass_detector_node.py"
    spec = importlib.util.spec_from_file_location("brass_detector_node", path)
    assert spec is not None and spec.loader is not None
    node = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(node)  # the module imports rclpy only inside main()
    call = node.BrassCaller(platform.url, "test/ros_detector@1.0", "detect_objects",
                            platform.token)
    cloud = camera_cloud(seed=9)
    outputs = call(cloud_bytes(cloud))
    ros_type, cdr = outputs["poses"]
    assert ros_type == "geometry_msgs/msg/PoseArray"
    (pose,) = poses_from_ros(deserialize(cdr, ros_type, RosFormat.CDR, "poses"))
    assert np.allclose(pose.position, expected_centroid(cloud), rtol=1e-6)
    assert outputs["labels"] == [f"{24 * 32 - 4} points"]
    bad = node.BrassCaller(platform.url, "test/ros_detector", "no_such_method", platform.token)
    with pytest.raises(RuntimeError, match="404"):
        bad(cloud_bytes(cloud))


def test_the_readme_curl_call_crops_a_cdr_cloud(platform: Any) -> None:
    """README, "ROS users": a CDR cloud to the bundled filter, other inputs in a header."""
    cloud = camera_cloud(seed=6)
    inputs = '{"box_min": [-1, -1, 0], "box_max": [1, 1, 2], "organized": true}'
    with platform.http() as http:
        response = http.post("/v1/services/brass/pointcloud_filter/1.0/crop",
                             content=cloud_bytes(cloud), headers={
            "content-type": f"{CDR}; type=sensor_msgs/msg/PointCloud2",
            "x-brass-inputs": inputs, "accept": f"{CDR}; output=point_cloud"})
    assert response.status_code == 200, response.text
    message = deserialize(response.content, "sensor_msgs/msg/PointCloud2", RosFormat.CDR, "r")
    assert message.header.stamp.sec * 10**9 + message.header.stamp.nanosec == STAMP
    cropped = point_cloud_from_ros(message)
    inside = (np.abs(cloud.xyz[..., :2]) <= 1).all(-1) & (cloud.xyz[..., 2] >= 0) & \
        (cloud.xyz[..., 2] <= 2)
    assert cropped.shape == cloud.shape and cropped.frame == cloud.frame
    assert np.array_equal(np.isfinite(cropped.xyz).all(-1), inside)
    assert np.array_equal(cropped.xyz[inside], cloud.xyz[inside])
