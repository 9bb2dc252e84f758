"""sensor_msgs/Image, CompressedImage and CameraInfo ↔ Image, DepthImage and
CameraIntrinsics (issue 11): exact round trips, padded rows, big-endian data, and the field
named when a message is wrong."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
import pytest

from brass import CameraIntrinsics, DepthImage, Image, ValidationError
from brass.ros import (
    Compression,
    RosFormat,
    compressed_image_from_ros,
    compressed_image_to_ros,
    depth_image_from_ros,
    depth_image_to_ros,
    deserialize,
    image_from_ros,
    image_to_ros,
    intrinsics_from_ros,
    intrinsics_to_ros,
    serialize,
)
from brass.ros._messages import build, header

FORMATS = list(RosFormat)
RNG = np.random.default_rng(3)
BRASS_IMAGES = {
    "rgb8": RNG.integers(0, 256, (5, 7, 3), dtype=np.uint8),
    "bgr8": RNG.integers(0, 256, (5, 7, 3), dtype=np.uint8),
    "rgba8": RNG.integers(0, 256, (5, 7, 4), dtype=np.uint8),
    "mono8": RNG.integers(0, 256, (5, 7, 1), dtype=np.uint8),
    "mono16": RNG.integers(0, 65536, (5, 7, 1), dtype=np.uint16),
    "32FC1": RNG.normal(size=(5, 7, 1)).astype(np.float32),
}


def through_bytes(message: Any, fmt: RosFormat) -> Any:
    type_name = message.__msgtype__
    return deserialize(serialize(message, fmt), type_name, fmt, "message")


def raw_image(data: np.ndarray, encoding: str, *, padding: int = 0, big_endian: bool = False,
              fmt: RosFormat = RosFormat.CDR, **overrides: Any) -> Any:
    height, width = data.shape[:2]
    row = data.reshape(height, -1).astype(data.dtype.newbyteorder(">" if big_endian else "<"))
    rows = np.zeros((height, row.nbytes // max(height, 1) + padding), np.uint8)
    rows[:, :row.shape[1] * row.itemsize] = row.view(np.uint8).reshape(height, -1)
    values = dict(header=header(fmt, "camera", 0), height=height, width=width,
                  encoding=encoding, is_bigendian=int(big_endian), step=rows.shape[1],
                  data=rows.reshape(-1))
    values.update(overrides)
    return build(fmt, "sensor_msgs/msg/Image", **values)


# ---------------------------------------------------------------- Image


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
@pytest.mark.parametrize("encoding", sorted(BRASS_IMAGES))
def test_image_round_trips_exactly(fmt: RosFormat, encoding: str) -> None:
    original = Image(BRASS_IMAGES[encoding], encoding)
    message = through_bytes(image_to_ros(original, fmt, frame="cam", stamp_ns=3), fmt)
    assert message.encoding == encoding and message.header.frame_id == "cam"
    assert image_from_ros(message) == original
    again = serialize(image_to_ros(image_from_ros(message), fmt, frame="cam", stamp_ns=3), fmt)
    assert again == serialize(message, fmt)


@pytest.mark.parametrize("ros_encoding,brass_encoding,key", [
    ("16UC1", "mono16", "mono16"), ("8UC1", "mono8", "mono8")])
def test_ros_aliases_arrive_as_brass_encodings_and_can_be_written_back(
        ros_encoding: str, brass_encoding: str, key: str) -> None:
    message = raw_image(BRASS_IMAGES[key], ros_encoding)
    image = image_from_ros(message)
    assert image.encoding == brass_encoding
    assert np.array_equal(image.data, BRASS_IMAGES[key])
    back = image_to_ros(image, encoding=ros_encoding)
    assert back.encoding == ros_encoding and np.array_equal(back.data, message.data)


def test_padded_rows_and_big_endian_pixels() -> None:
    data = BRASS_IMAGES["mono16"]
    message = raw_image(data, "mono16", padding=6, big_endian=True)
    assert message.step == 7 * 2 + 6
    image = image_from_ros(through_bytes(message, RosFormat.CDR))
    assert np.array_equal(image.data, data) and image.data.dtype == np.dtype("<u2")


@pytest.mark.parametrize("overrides,named", [
    ({"encoding": "yuv422"}, ["encoding", "yuv422"]),
    ({"encoding": "8UC3"}, ["encoding", "8UC3"]),
    ({"step": 20}, [".step", "20", "21"]),
    ({"height": 6}, [".data", "105", "126"]),
], ids=["unknown-encoding", "ambiguous-encoding", "step-short", "data-short"])
def test_bad_images_name_the_field(overrides: dict[str, Any], named: list[str]) -> None:
    encoding = overrides.pop("encoding", "rgb8")
    message = raw_image(BRASS_IMAGES["rgb8"], encoding, **overrides)
    with pytest.raises(ValidationError) as caught:
        image_from_ros(message, "input 'image'")
    assert caught.value.message.startswith("input 'image'")
    for text in named:
        assert text in caught.value.message


def test_an_encoding_that_cannot_carry_the_image_is_refused() -> None:
    with pytest.raises(ValidationError, match="'16UC1' cannot carry a rgb8 image"):
        image_to_ros(Image(BRASS_IMAGES["rgb8"], "rgb8"), encoding="16UC1")


# ---------------------------------------------------------------- depth


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_every_16uc1_millimetre_value_survives_metres_and_back(fmt: RosFormat) -> None:
    millimetres = np.arange(65536, dtype=np.uint16).reshape(256, 256, 1)
    message = raw_image(millimetres, "16UC1", fmt=fmt)
    depth = depth_image_from_ros(through_bytes(message, fmt))
    assert depth.data.dtype == np.float32 and depth.data[0, 1] == np.float32(0.001)
    back = depth_image_to_ros(depth, fmt, encoding="16UC1")
    assert np.array_equal(back.data, message.data)


def test_32fc1_depth_round_trips_bit_for_bit_with_nan() -> None:
    metres = RNG.uniform(0.2, 5.0, (4, 6)).astype(np.float32)
    metres[1, 2] = np.nan
    depth = DepthImage(metres)
    message = through_bytes(depth_image_to_ros(depth), RosFormat.CDR)
    assert message.encoding == "32FC1"
    assert depth_image_from_ros(message) == depth


def test_depth_out_of_16uc1_range_and_colour_images_are_refused() -> None:
    with pytest.raises(ValidationError, match="65.535 m"):
        depth_image_to_ros(DepthImage(np.full((2, 2), 70.0, np.float32)), encoding="16UC1")
    with pytest.raises(ValidationError, match="encoding: a depth image is 32FC1"):
        depth_image_from_ros(raw_image(BRASS_IMAGES["rgb8"], "rgb8"), "input 'depth'")


# ---------------------------------------------------------------- CompressedImage


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "rgba8", "mono8", "mono16"])
def test_png_round_trips_exactly(encoding: str) -> None:
    original = Image(BRASS_IMAGES[encoding], encoding)
    message = through_bytes(compressed_image_to_ros(original, stamp_ns=5), RosFormat.CDR)
    assert message.format.startswith(f"{encoding}; png compressed")
    assert compressed_image_from_ros(message) == original


def test_jpeg_decodes_like_opencv_and_stays_close() -> None:
    smooth = np.zeros((32, 48, 3), np.uint8)
    smooth[..., 0] = np.linspace(0, 255, 48, dtype=np.uint8)
    smooth[..., 1] = 128
    message = compressed_image_to_ros(Image(smooth, "rgb8"), compression=Compression.JPEG)
    decoded = compressed_image_from_ros(message)
    expected = cv2.cvtColor(cv2.imdecode(message.data, cv2.IMREAD_UNCHANGED),
                            cv2.COLOR_BGR2RGB)
    assert decoded.encoding == "rgb8" and np.array_equal(decoded.data, expected)
    assert np.abs(decoded.data.astype(int) - smooth).mean() < 3


def test_bare_container_formats_decode_in_opencv_order() -> None:
    bgr = BRASS_IMAGES["bgr8"]
    _, png = cv2.imencode(".png", bgr)
    message = build(RosFormat.CDR, "sensor_msgs/msg/CompressedImage",
                    header=header(RosFormat.CDR, "", 0), format="png", data=png.reshape(-1))
    assert compressed_image_from_ros(message) == Image(bgr, "bgr8")


@pytest.mark.parametrize("fmt_text,data,named", [
    ("jpeg", "png", "format says jpeg, but the data is png"),
    ("png", "garbage", "format says png, but the data is unrecognised bytes"),
    ("tiff", "png", "names no known compression"),
    ("16UC1; compressedDepth png", "png", "compressedDepth"),
    ("png", "truncated", "not a decodable png"),
])
def test_bad_compressed_images_name_the_field(fmt_text: str, data: str, named: str) -> None:
    _, png = cv2.imencode(".png", BRASS_IMAGES["bgr8"])
    payload = {"png": png.reshape(-1), "garbage": np.arange(40, dtype=np.uint8),
               "truncated": png.reshape(-1)[:30]}[data]
    message = build(RosFormat.CDR, "sensor_msgs/msg/CompressedImage",
                    header=header(RosFormat.CDR, "", 0), format=fmt_text, data=payload)
    with pytest.raises(ValidationError) as caught:
        compressed_image_from_ros(message, "input 'image'")
    assert caught.value.message.startswith("input 'image'") and named in caught.value.message


# ---------------------------------------------------------------- CameraInfo


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
@pytest.mark.parametrize("distortion", [(), (0.1, -0.2, 0.001, 0.002, 0.05),
                                        (0.1, -0.2, 0.001, 0.002, 0.05, 0.01, 0.02, 0.03)],
                         ids=["none", "plumb_bob", "rational_polynomial"])
def test_camera_info_round_trips_exactly(fmt: RosFormat, distortion: tuple[float, ...]) -> None:
    original = CameraIntrinsics(width=640, height=480, fx=525.5, fy=524.25, cx=319.75,
                                cy=239.5, distortion=distortion)
    message = through_bytes(intrinsics_to_ros(original, fmt, frame="rgb_optical", stamp_ns=1),
                            fmt)
    assert intrinsics_from_ros(message) == original
    model = "rational_polynomial" if len(distortion) == 8 else "plumb_bob"
    assert message.distortion_model == model
    again = serialize(intrinsics_to_ros(intrinsics_from_ros(message), fmt, frame="rgb_optical",
                                        stamp_ns=1), fmt)
    assert again == serialize(message, fmt)


@pytest.mark.parametrize("change,named", [
    ({"k": [0.0] * 9}, "K: fx = 0"),
    ({"k": [500.0, 0.5, 320, 0, 500, 240, 0, 0, 1]}, "skew K[1] is 0.5"),
    ({"distortion_model": "equidistant"}, "distortion_model: 'equidistant'"),
    ({"d": np.zeros(6)}, "'plumb_bob' with 6 coefficients"),
    ({"width": 0}, "width and height must be positive"),
])
def test_bad_camera_info_names_the_field(change: dict[str, Any], named: str) -> None:
    message = intrinsics_to_ros(CameraIntrinsics(640, 480, 500, 500, 320, 240,
                                                 (0.0,) * 5))
    for name, value in change.items():
        setattr(message, name, np.asarray(value, dtype=np.float64) if name in "kd" else value)
    with pytest.raises(ValidationError) as caught:
        intrinsics_from_ros(message, "input 'intrinsics'")
    assert caught.value.message.startswith("input 'intrinsics'")
    assert named in caught.value.message


@pytest.mark.parametrize("compression", ["png", "jpeg"])
def test_declared_sizes_are_read_from_the_header(compression: str) -> None:
    from brass.ros._compressed_image import _jpeg_size, _png_size

    _, encoded = cv2.imencode(f".{compression}".replace("jpeg", "jpg"),
                              np.zeros((37, 53, 3), np.uint8))
    size = (_png_size if compression == "png" else _jpeg_size)(encoded.tobytes())
    assert size == (53, 37)


def test_an_image_bomb_is_refused_before_decoding() -> None:
    from brass import PayloadTooLarge

    _, png = cv2.imencode(".png", np.zeros((4, 4), np.uint8))
    bomb = bytearray(png.tobytes())
    bomb[16:24] = (100_000).to_bytes(4, "big") * 2  # IHDR: 100000 × 100000
    message = build(RosFormat.CDR, "sensor_msgs/msg/CompressedImage",
                    header=header(RosFormat.CDR, "", 0), format="png",
                    data=np.frombuffer(bytes(bomb), np.uint8))
    with pytest.raises(PayloadTooLarge, match="100000×100000 png is over the limit"):
        compressed_image_from_ros(message, "input 'image'")
