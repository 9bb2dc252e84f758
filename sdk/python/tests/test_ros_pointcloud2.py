"""sensor_msgs/PointCloud2 ↔ PointCloud (issue 11): exact round trips in both ROS families,
any field order, padding and byte order, and layouts that do not match their data refused
with the field named."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from brass import BadRequest, PointCloud, ValidationError
from brass.ros import (
    PointFieldType,
    RosFormat,
    deserialize,
    point_cloud_from_ros,
    point_cloud_to_ros,
    serialize,
)
from brass.ros._messages import build, header

FORMATS = list(RosFormat)
F32, U32, U8, F64 = (PointFieldType.FLOAT32, PointFieldType.UINT32, PointFieldType.UINT8,
                     PointFieldType.FLOAT64)


def cloud(shape: tuple[int, ...] = (6, 8), rgb: bool = True, normals: bool = False,
          seed: int = 0) -> PointCloud:
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(*shape, 3)).astype(np.float32)
    if xyz.size:
        xyz.reshape(-1, 3)[1] = np.nan  # a missing point keeps its place
    return PointCloud(
        xyz=xyz, rgb=rng.integers(0, 256, (*shape, 3), dtype=np.uint8) if rgb else None,
        normals=rng.normal(size=(*shape, 3)).astype(np.float32) if normals else None,
        frame="camera_depth_optical_frame")


def through_bytes(message: Any, fmt: RosFormat) -> Any:
    return deserialize(serialize(message, fmt), "sensor_msgs/msg/PointCloud2", fmt, "cloud")


def hand_made(points: np.ndarray, fields: list[tuple[str, int, PointFieldType]], *,
              row_padding: int = 0, big_endian: bool = False,
              fmt: RosFormat = RosFormat.CDR, **overrides: Any) -> Any:
    """A PointCloud2 whose bytes are ``points`` (a structured array, H×W), rows padded."""
    height, width = points.shape
    step = points.dtype.itemsize
    rows = np.zeros((height, width * step + row_padding), dtype=np.uint8)
    rows[:, :width * step] = points.view(np.uint8).reshape(height, width * step)
    values = dict(header=header(fmt, "sensor", 7), height=height, width=width,
                  fields=[build(fmt, "sensor_msgs/msg/PointField", name=n, offset=o,
                                datatype=int(t), count=1) for n, o, t in fields],
                  is_bigendian=big_endian, point_step=step, row_step=width * step + row_padding,
                  data=rows.reshape(-1), is_dense=False)
    values.update(overrides)
    return build(fmt, "sensor_msgs/msg/PointCloud2", **values)


def packed(rgb: np.ndarray) -> np.ndarray:
    """0x00RRGGBB words of an (..., 3) uint8 colour array."""
    r, g, b = (rgb[..., i].astype(np.uint32) for i in range(3))
    return (r << 16) | (g << 8) | b


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
@pytest.mark.parametrize("shape,rgb,normals", [((6, 8), True, False), ((6, 8), False, False),
                                               ((6, 8), True, True), ((50,), True, False),
                                               ((0,), False, False)],
                         ids=["organized-rgb", "organized-xyz", "organized-normals",
                              "unorganized", "empty"])
def test_brass_to_ros_and_back_is_exact(fmt: RosFormat, shape: tuple[int, ...], rgb: bool,
                                        normals: bool) -> None:
    original = cloud(shape, rgb, normals)
    message = through_bytes(point_cloud_to_ros(original, fmt, stamp_ns=12_000_000_345), fmt)
    back = point_cloud_from_ros(message)
    assert back == original
    assert back.organized == original.organized and back.shape == original.shape
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (12, 345)
    assert message.is_dense is False or not shape[0]


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_ros_to_brass_and_back_gives_the_same_bytes(fmt: RosFormat) -> None:
    """A message in the layout Brass writes comes back byte for byte."""
    first = serialize(point_cloud_to_ros(cloud(normals=True), fmt, stamp_ns=99), fmt)
    message = deserialize(first, "sensor_msgs/PointCloud2", fmt, "cloud")
    again = serialize(point_cloud_to_ros(point_cloud_from_ros(message), fmt, stamp_ns=99), fmt)
    assert again == first


@pytest.mark.parametrize("rgb_datatype", [F32, U32])
def test_written_colour_is_packed_0x00rrggbb(rgb_datatype: PointFieldType) -> None:
    original = cloud()
    message = point_cloud_to_ros(original, rgb_datatype=rgb_datatype)
    by_name = {f.name: f for f in message.fields}
    assert by_name["rgb"].datatype == rgb_datatype and message.point_step == 16
    words = np.frombuffer(message.data.tobytes(), dtype="<u4").reshape(6, 8, 4)[..., 3]
    assert np.array_equal(words, packed(original.rgb))
    assert point_cloud_from_ros(message) == original


# ---------------------------------------------------------------- any layout


def test_any_field_order_padding_and_row_padding() -> None:
    """rgb first, then z, a gap, x, intensity and y; every row padded by 10 bytes."""
    expected = cloud((4, 5))
    dtype = np.dtype({"names": ["rgb", "z", "x", "intensity", "y"],
                      "formats": ["<f4", "<f4", "<f4", "<f4", "<f4"],
                      "offsets": [0, 4, 12, 16, 24], "itemsize": 32})
    points = np.zeros((4, 5), dtype=dtype)
    for i, axis in enumerate("xyz"):
        points[axis] = expected.xyz[..., i]
    points["rgb"] = packed(expected.rgb).view("<f4")
    points["intensity"] = 7.0
    message = hand_made(points, [("rgb", 0, F32), ("z", 4, F32), ("x", 12, F32),
                                 ("intensity", 16, F32), ("y", 24, F32)], row_padding=10)
    got = point_cloud_from_ros(message)
    assert np.array_equal(got.xyz, expected.xyz, equal_nan=True)
    assert np.array_equal(got.rgb, expected.rgb)
    assert got.frame == "sensor" and got.normals is None


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_big_endian_data_with_uint32_rgba(fmt: RosFormat) -> None:
    expected = cloud((3, 4))
    dtype = np.dtype({"names": ["x", "y", "z", "rgba"], "formats": [">f4", ">f4", ">f4", ">u4"],
                      "offsets": [0, 4, 8, 16], "itemsize": 20})
    points = np.zeros((3, 4), dtype=dtype)
    for i, axis in enumerate("xyz"):
        points[axis] = expected.xyz[..., i]
    points["rgba"] = packed(expected.rgb) | np.uint32(0xFF000000)  # alpha is ignored
    message = through_bytes(hand_made(points, [("x", 0, F32), ("y", 4, F32), ("z", 8, F32),
                                               ("rgba", 16, U32)], big_endian=True, fmt=fmt),
                            fmt)
    got = point_cloud_from_ros(message)
    assert np.array_equal(got.xyz, expected.xyz, equal_nan=True)
    assert np.array_equal(got.rgb, expected.rgb)


def test_separate_colour_bytes_and_float64_coordinates() -> None:
    expected = cloud((1, 30))  # height 1: an unorganized cloud
    dtype = np.dtype({"names": ["x", "y", "z", "b", "g", "r"],
                      "formats": ["<f8", "<f8", "<f8", "u1", "u1", "u1"],
                      "offsets": [0, 8, 16, 24, 25, 26], "itemsize": 28})
    points = np.zeros((1, 30), dtype=dtype)
    for i, axis in enumerate("xyz"):
        points[axis] = expected.xyz[..., i]
    for i, channel in enumerate("rgb"):
        points[channel] = expected.rgb[..., i]
    message = hand_made(points, [("x", 0, F64), ("y", 8, F64), ("z", 16, F64), ("b", 24, U8),
                                 ("g", 25, U8), ("r", 26, U8)])
    got = point_cloud_from_ros(message)
    assert not got.organized and got.xyz.shape == (30, 3)
    assert np.array_equal(got.xyz, expected.xyz.reshape(30, 3), equal_nan=True)
    assert np.array_equal(got.rgb, expected.rgb.reshape(30, 3))


def test_normals_that_are_not_consecutive() -> None:
    expected = cloud((2, 3), rgb=False, normals=True)
    names = ["normal_z", "x", "normal_x", "y", "z", "normal_y"]
    dtype = np.dtype({"names": names, "formats": ["<f4"] * 6,
                      "offsets": [0, 4, 8, 12, 16, 20], "itemsize": 24})
    points = np.zeros((2, 3), dtype=dtype)
    for i, axis in enumerate("xyz"):
        points[axis] = expected.xyz[..., i]
        points[f"normal_{axis}"] = expected.normals[..., i]
    message = hand_made(points, [(n, 4 * i, F32) for i, n in enumerate(names)])
    assert point_cloud_from_ros(message) == PointCloud(xyz=expected.xyz,
                                                       normals=expected.normals, frame="sensor")


# ---------------------------------------------------------------- bad input


def xyz_points(height: int = 2, width: int = 3) -> np.ndarray:
    dtype = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3,
                      "offsets": [0, 4, 8], "itemsize": 16})
    return np.zeros((height, width), dtype=dtype)


XYZ = [("x", 0, F32), ("y", 4, F32), ("z", 8, F32)]


@pytest.mark.parametrize("fields,overrides,named", [
    (XYZ, {"row_step": 40}, ["row_step", "40", "48"]),
    (XYZ, {"point_step": 20}, ["row_step", "60"]),
    (XYZ, {"data": np.zeros(95, np.uint8)}, [".data", "95", "96"]),
    (XYZ, {"height": 3}, [".data", "96", "144"]),
    ([("x", 0, F32), ("y", 4, F32), ("z", 14, F32)], {}, ["fields[2] ('z').offset", "18",
                                                            "point_step 16"]),
    ([("x", 0, F32), ("y", 4, F32), ("z", 4, F32)], {}, ["fields[2] ('z').offset",
                                                           "overlap field 'y'"]),
    ([("x", 0, F32), ("y", 4, F32)], {}, ["fields", "'z'"]),
    ([*XYZ, ("rgb", 12, PointFieldType.UINT16)], {}, ["fields[3] ('rgb').datatype", "UINT16"]),
    ([("x", 0, F32), ("y", 4, F32), ("z", 8, PointFieldType.INT32)], {},
     ["fields[2] ('z').datatype"]),
    ([*XYZ[:2], ("z", 8, 9)], {}, ["fields[2] ('z').datatype", "9"]),
    ([*XYZ, ("x", 12, F32)], {}, ["fields[3] ('x')", "twice"]),
], ids=["row_step-short", "point_step-large", "data-short", "height-large", "offset-past-step",
        "overlap", "missing-z", "rgb-uint16", "integer-z", "unknown-datatype", "duplicate"])
def test_layouts_that_do_not_match_their_data_name_the_field(
        fields: list[Any], overrides: dict[str, Any], named: list[str]) -> None:
    message = hand_made(xyz_points(), fields, **overrides)
    with pytest.raises(ValidationError) as caught:
        point_cloud_from_ros(message, "input 'point_cloud'")
    assert caught.value.status == 422
    assert caught.value.message.startswith("input 'point_cloud'")
    for text in named:
        assert text in caught.value.message


def test_count_other_than_one_is_refused() -> None:
    message = hand_made(xyz_points(), XYZ)
    message.fields[0].count = 2
    with pytest.raises(ValidationError, match=r"fields\[0\] \('x'\)"):
        point_cloud_from_ros(message)


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
@pytest.mark.parametrize("keep,field", [(10, "header.stamp.nanosec"), (70, "fields["),
                                        (-100, "data"), (-1, "is_dense")],
                         ids=["stamp", "fields", "data", "last-byte"])
def test_truncated_buffers_are_bad_requests_naming_the_field(fmt: RosFormat, keep: int,
                                                             field: str) -> None:
    raw = serialize(point_cloud_to_ros(cloud(), fmt), fmt)
    with pytest.raises(BadRequest) as caught:
        deserialize(raw[:keep], "sensor_msgs/msg/PointCloud2", fmt, "input 'point_cloud'")
    assert caught.value.status == 400
    message = caught.value.message
    assert message.startswith(f"input 'point_cloud': {len(raw[:keep])} bytes are not a whole "
                              f"{fmt.value} sensor_msgs/msg/PointCloud2 message (truncated: "
                              f"field '{field}")


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.value)
def test_every_cut_of_a_message_is_found(fmt: RosFormat) -> None:
    raw = serialize(point_cloud_to_ros(cloud((2, 3), normals=True), fmt, stamp_ns=5), fmt)
    for keep in range(len(raw)):
        with pytest.raises(BadRequest, match=r"\(truncated: field '[^']+' needs \d+ byte"):
            deserialize(raw[:keep], "sensor_msgs/msg/PointCloud2", fmt, "cloud")
