"""The wire types (DESIGN.md, "Wire protocol"): round trips through both codecs, strict
decoding of wire data and validation messages that name the location."""

from __future__ import annotations

import collections
import enum
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import brass
from brass import (
    ArrayOf,
    Bool,
    Bytes,
    CameraIntrinsics,
    DepthImage,
    Float,
    Image,
    Int,
    Json,
    Matrix,
    Mesh,
    PointCloud,
    Pose,
    String,
    Transform,
    Vector,
)
from brass._codec import decode_binary, decode_verbose, encode_binary, encode_verbose
from brass._types import parse_type_name

Codec = tuple[Callable[[Any], bytes], Callable[[bytes], Any]]
CODECS = {"binary": (encode_binary, decode_binary), "verbose": (encode_verbose, decode_verbose)}

HALF = math.sqrt(0.5)


def through(codec: Codec, spec: Any, value: Any, where: str = "input 'x'") -> Any:
    encode, decode = codec
    return spec.from_wire(decode(encode(spec.to_wire(value))), where)


@pytest.fixture(params=sorted(CODECS))
def codec(request: pytest.FixtureRequest) -> Codec:
    return CODECS[request.param]


def intrinsics(width: int = 4, height: int = 3) -> CameraIntrinsics:
    return CameraIntrinsics(width=width, height=height, fx=525.0, fy=524.5, cx=1.5, cy=1.25,
                            distortion=(0.1, -0.05, 0.001, 0.002, 0.0))


def organized_cloud() -> PointCloud:
    rng = np.random.default_rng(1)
    xyz = rng.normal(size=(3, 4, 3)).astype(np.float32)
    xyz[0, 1] = np.nan  # a missing point keeps its place in an organized cloud
    return PointCloud(xyz=xyz, rgb=rng.integers(0, 256, (3, 4, 3), dtype=np.uint8),
                      normals=rng.normal(size=(3, 4, 3)).astype(np.float32),
                      intrinsics=intrinsics(4, 3), gravity=[0.0, 0.0, -1.0], frame="camera")


def values() -> dict[str, tuple[Any, Any]]:
    """(type, value) for every type, named for the test ids."""
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 3.0, (5, 6)).astype(np.float32)
    depth[2, 3] = np.nan
    return {
        "Pose": (Pose, Pose(position=[1.0, -2.0, 3.5], orientation=[0.0, 0.0, HALF, HALF],
                            frame="world")),
        "Pose-default": (Pose, Pose()),
        "Transform": (Transform, Transform(translation=[0.1, 0.2, 0.3],
                                           rotation=[HALF, 0.0, 0.0, HALF],
                                           parent_frame="base", child_frame="camera")),
        "CameraIntrinsics": (CameraIntrinsics, intrinsics()),
        "CameraIntrinsics-no-distortion": (
            CameraIntrinsics, CameraIntrinsics(width=640, height=480, fx=500, fy=500, cx=320,
                                               cy=240)),
        "Image-rgb8": (Image, Image(rng.integers(0, 256, (4, 5, 3), dtype=np.uint8), "rgb8")),
        "Image-mono8": (Image, Image(rng.integers(0, 256, (4, 5), dtype=np.uint8), "mono8")),
        "Image-mono16": (Image, Image(rng.integers(0, 65536, (4, 5, 1), dtype=np.uint16),
                                      "mono16")),
        "Image-32FC1": (Image, Image(rng.normal(size=(4, 5)).astype(np.float32), "32FC1")),
        "DepthImage": (DepthImage, DepthImage(depth, intrinsics(6, 5))),
        "DepthImage-bare": (DepthImage, DepthImage(depth)),
        "PointCloud-organized": (PointCloud, organized_cloud()),
        "PointCloud-unorganized": (PointCloud, PointCloud(
            xyz=rng.normal(size=(7, 3)).astype(np.float32),
            rgb=rng.integers(0, 256, (7, 3), dtype=np.uint8))),
        "PointCloud-xyz-only": (PointCloud, PointCloud(xyz=np.zeros((2, 3), np.float32))),
        "Mesh": (Mesh, Mesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                            faces=[[0, 1, 2], [0, 1, 3], [1, 2, 3]],
                            normals=rng.normal(size=(4, 3)).astype(np.float32),
                            colors=rng.integers(0, 256, (4, 3), dtype=np.uint8),
                            uvs=rng.uniform(size=(4, 2)).astype(np.float32))),
        "Mesh-bare": (Mesh, Mesh(vertices=np.eye(3, dtype=np.float32), faces=[[0, 1, 2]])),
        "Matrix": (Matrix, rng.normal(size=(3, 4))),
        "Matrix-int32": (Matrix, np.arange(6, dtype=np.int32).reshape(2, 3)),
        "Vector": (Vector, rng.normal(size=5)),
        "Vector-float32": (Vector, np.arange(4, dtype=np.float32)),
        "String": (String, "plastic_banana ✓"),
        "String-empty": (String, ""),
        "Int": (Int, -(2**40) + 3),
        "Int-zero": (Int, 0),
        "Float": (Float, -1.25e-7),
        "Bool-true": (Bool, True),
        "Bool-false": (Bool, False),
        "Bytes": (Bytes, bytes(range(256))),
        "Bytes-empty": (Bytes, b""),
        "Json": (Json, {"a": [1, 2.5, None, True], "b": {"c": "d"}, "e": []}),
        "Json-list": (Json, [1, "two", {"three": 3.0}]),
        "Json-scalar": (Json, None),
        "Pose[...]": (Pose[...], [Pose(), Pose(position=[1, 2, 3], frame="f")]),
        "Pose[...]-empty": (Pose[...], []),
        "String[...]": (String[...], ["a", "b", ""]),
        "PointCloud[...]": (PointCloud[...], [organized_cloud(),
                                              PointCloud(xyz=np.ones((1, 3), np.float32))]),
        "Float[...]": (Float[...], [0.5, -2.0]),
    }


def same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype
                and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(map(same, a, b))
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("name", sorted(values()))
def test_round_trip(codec: Codec, name: str) -> None:
    spec, value = values()[name]

    back = through(codec, spec, value)

    assert same(value, back), (value, back)


def test_round_trip_keeps_array_dtypes_and_layout(codec: Codec) -> None:
    cloud = organized_cloud()

    back = through(codec, PointCloud, cloud)

    assert back.organized and back.shape == (3, 4) and len(back) == 12
    assert back.xyz.dtype == np.float32 and back.rgb.dtype == np.uint8
    assert back.normals.dtype == np.float32
    assert back.gravity.tolist() == [0.0, 0.0, -1.0]
    assert back.intrinsics == intrinsics(4, 3)
    assert np.isnan(back.xyz[0, 1]).all()


def test_pose_round_trip_is_exact_for_arbitrary_unit_quaternions(codec: Codec) -> None:
    # Decoding must not change a valid pose: a receiver comparing poses (or hashing
    # them for a cache) must see the pose that was sent.
    rng = np.random.default_rng(0)
    changed = []
    for _ in range(200):
        quat = rng.normal(size=4)
        pose = Pose(position=rng.normal(size=3), orientation=quat / np.linalg.norm(quat))
        back = through(codec, Pose, pose)
        if back != pose:
            changed.append((pose.orientation.tolist(), back.orientation.tolist()))

    assert changed == []


def test_image_hxw_is_promoted_to_one_channel() -> None:
    image = Image(np.zeros((4, 5), np.uint8), "mono8")
    wire = Image.from_wire({"data": np.zeros((4, 5), np.uint16), "encoding": "mono16"},
                           "input 'image'")

    assert image.data.shape == (4, 5, 1)
    assert (image.height, image.width) == (4, 5)
    assert wire.data.shape == (4, 5, 1) and wire.data.dtype == np.uint16


def test_pose_is_normalised_and_has_a_matrix() -> None:
    pose = Pose(position=[1, 2, 3], orientation=[0, 0, 1.0000001, 0])

    assert np.linalg.norm(pose.orientation) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(pose.matrix(), [[-1, 0, 0, 1], [0, -1, 0, 2], [0, 0, 1, 3],
                                               [0, 0, 0, 1]], atol=1e-6)


# ---------------------------------------------------------------- strict wire decoding


def test_from_wire_rejects_float64_xyz_but_the_constructor_converts() -> None:
    xyz = np.zeros((4, 3), np.float64)

    with pytest.raises(brass.ValidationError) as info:
        PointCloud.from_wire({"xyz": xyz}, "input 'cloud'")
    cloud = PointCloud(xyz=xyz)

    assert "input 'cloud'.xyz" in info.value.message
    assert "float32" in info.value.message and "float64" in info.value.message
    assert cloud.xyz.dtype == np.float32 and cloud.xyz.shape == (4, 3)


def test_from_wire_rejects_other_dtypes_for_images_depth_and_rgb() -> None:
    cases = [
        (Image, {"data": np.zeros((2, 2, 3), np.float32), "encoding": "rgb8"},
         "input 'image'.data", "uint8"),
        (DepthImage, {"data": np.zeros((2, 2), np.float64)}, "input 'image'.data", "float32"),
        (PointCloud, {"xyz": np.zeros((2, 3), np.float32), "rgb": np.zeros((2, 3), np.int64)},
         "input 'image'.rgb", "uint8"),
        (Mesh, {"vertices": np.zeros((3, 3)), "faces": np.array([[0, 1, 2]]),
                "normals": np.zeros((3, 3), np.float64)}, "input 'image'.normals", "float32"),
    ]
    for spec, tree, where, expected in cases:
        with pytest.raises(brass.ValidationError) as info:
            spec.from_wire(tree, "input 'image'")
        assert where in info.value.message and expected in info.value.message, spec


def test_nested_lists_are_accepted_on_the_wire_for_small_arrays() -> None:
    cloud = PointCloud.from_wire({"xyz": [[0, 0, 1], [1, 2, 3]]}, "input 'cloud'")

    assert cloud.xyz.dtype == np.float32
    assert cloud.xyz.tolist() == [[0, 0, 1], [1, 2, 3]]


# ---------------------------------------------------------------- validation errors


def cloud_tree(**fields: Any) -> dict[str, Any]:
    return {"xyz": np.zeros((3, 4, 3), np.float32), **fields}


POSE = {"position": [0.0, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]}

INVALID: dict[str, tuple[Any, Any, str, list[str]]] = {
    # name: (type, wire tree, where, fragments the message must hold)
    "cloud-xyz-shape": (PointCloud, {"xyz": np.zeros((5, 2), np.float32)}, "input 'cloud'",
                        ["input 'cloud'.xyz", "(N, 3)", "(5, 2)"]),
    "cloud-xyz-rank": (PointCloud, {"xyz": np.zeros(3, np.float32)}, "input 'cloud'",
                       ["input 'cloud'.xyz", "(3,)"]),
    "cloud-rgb-layout": (PointCloud, cloud_tree(rgb=np.zeros((12, 3), np.uint8)),
                         "input 'cloud'", ["input 'cloud'.rgb", "(3, 4, 3)", "(12, 3)"]),
    "cloud-normals-layout": (PointCloud, cloud_tree(normals=np.zeros((3, 5, 3), np.float32)),
                             "input 'cloud'", ["input 'cloud'.normals", "(3, 5, 3)"]),
    "cloud-unknown-field": (PointCloud, cloud_tree(colour=np.zeros((3, 4, 3), np.uint8)),
                            "input 'cloud'", ["input 'cloud'", "colour", "rgb"]),
    "cloud-missing-xyz": (PointCloud, {"rgb": np.zeros((2, 3), np.uint8)}, "input 'cloud'",
                          ["input 'cloud'", "missing", "xyz"]),
    "cloud-not-an-object": (PointCloud, "cloud", "input 'cloud'",
                            ["input 'cloud'", "PointCloud", "str"]),
    "cloud-intrinsics-size": (PointCloud, cloud_tree(intrinsics=CameraIntrinsics.to_wire(
        intrinsics(width=5, height=3))), "input 'cloud'",
        ["input 'cloud'.intrinsics", "5×3", "4×3"]),
    "cloud-gravity-shape": (PointCloud, cloud_tree(gravity=[0.0, -1.0]), "input 'cloud'",
                            ["input 'cloud'.gravity", "(3,)", "(2,)"]),
    "cloud-gravity-nan": (PointCloud, cloud_tree(gravity=[0.0, math.nan, 1.0]),
                          "input 'cloud'", ["input 'cloud'.gravity", "finite"]),
    "pose-missing-orientation": (Pose, {"position": [0.0, 0.0, 0.0]}, "input 'pose'",
                                 ["input 'pose'", "missing", "orientation"]),
    "pose-unknown-field": (Pose, {**POSE, "velocity": [0, 0, 0]}, "input 'pose'",
                           ["input 'pose'", "velocity", "position"]),
    "pose-non-unit-quaternion": (Pose, {**POSE, "orientation": [0.0, 0.0, 0.0, 2.0]},
                                 "input 'pose'", ["input 'pose'.orientation", "unit quaternion",
                                                  "2"]),
    "pose-zero-quaternion": (Pose, {**POSE, "orientation": [0.0, 0.0, 0.0, 0.0]},
                             "input 'pose'", ["input 'pose'.orientation", "unit quaternion"]),
    "pose-quaternion-shape": (Pose, {**POSE, "orientation": [0.0, 0.0, 1.0]}, "input 'pose'",
                              ["input 'pose'.orientation", "(4,)", "(3,)"]),
    "pose-nan-position": (Pose, {**POSE, "position": [math.nan, 0.0, 0.0]}, "input 'pose'",
                          ["input 'pose'.position", "finite"]),
    "pose-inf-position": (Pose, {**POSE, "position": [0.0, math.inf, 0.0]}, "input 'pose'",
                          ["input 'pose'.position", "finite"]),
    "pose-frame-type": (Pose, {**POSE, "frame": 3}, "input 'pose'",
                        ["input 'pose'.frame", "String", "int"]),
    "pose-position-text": (Pose, {**POSE, "position": "origin"}, "input 'pose'",
                           ["input 'pose'.position", "numeric array", "str"]),
    "transform-missing-rotation": (Transform, {"translation": [0, 0, 0]}, "input 'tf'",
                                   ["input 'tf'", "missing", "rotation"]),
    "poses-item": (Pose[...], [POSE, {**POSE, "orientation": [1.0, 1.0, 0.0, 0.0]}],
                   "input 'poses'", ["input 'poses'[1].orientation", "unit quaternion"]),
    "poses-not-a-list": (Pose[...], POSE, "input 'poses'",
                         ["input 'poses'", "expected a list"]),
    "mesh-face-too-large": (Mesh, {"vertices": np.zeros((3, 3)),
                                   "faces": np.array([[0, 1, 3]])}, "input 'mesh'",
                            ["input 'mesh'.faces", "[0, 3)", "3"]),
    "mesh-face-negative": (Mesh, {"vertices": np.zeros((3, 3)),
                                  "faces": np.array([[0, -1, 2]])}, "input 'mesh'",
                           ["input 'mesh'.faces", "[0, 3)", "-1"]),
    "mesh-float-faces": (Mesh, {"vertices": np.zeros((3, 3)),
                                "faces": np.array([[0.0, 1.0, 2.0]])}, "input 'mesh'",
                         ["input 'mesh'.faces", "float64"]),
    "mesh-colors-per-vertex": (Mesh, {"vertices": np.zeros((3, 3)),
                                      "faces": np.array([[0, 1, 2]]),
                                      "colors": np.zeros((2, 3), np.uint8)}, "input 'mesh'",
                               ["input 'mesh'.colors", "(3, 3)", "(2, 3)"]),
    "image-encoding": (Image, {"data": np.zeros((2, 2, 3), np.uint8), "encoding": "yuv422"},
                       "input 'image'", ["input 'image'.encoding", "rgb8", "yuv422"]),
    "image-channels": (Image, {"data": np.zeros((2, 2), np.uint8), "encoding": "rgb8"},
                       "input 'image'", ["input 'image'.data", "rgb8", "(2, 2)"]),
    "depth-rank": (DepthImage, {"data": np.zeros((2, 2, 1), np.float32)}, "input 'depth'",
                   ["input 'depth'.data", "(N, M)", "(2, 2, 1)"]),
    "intrinsics-bool-width": (CameraIntrinsics, {**CameraIntrinsics.to_wire(intrinsics()),
                                                 "width": True}, "input 'camera'",
                              ["input 'camera'.width", "Int", "bool"]),
    "intrinsics-negative-fx": (CameraIntrinsics, {**CameraIntrinsics.to_wire(intrinsics()),
                                                  "fx": -1.0}, "input 'camera'",
                               ["input 'camera'", "fx"]),
    "intrinsics-missing": (CameraIntrinsics, {"width": 4, "height": 3}, "input 'camera'",
                           ["input 'camera'", "missing", "fx"]),
    "int-bool": (Int, True, "input 'count'", ["input 'count'", "Int", "bool"]),
    "int-float": (Int, 1.0, "input 'count'", ["input 'count'", "Int", "float"]),
    "int-string": (Int, "1", "input 'count'", ["input 'count'", "Int", "str"]),
    "float-bool": (Float, False, "input 'scale'", ["input 'scale'", "Float", "bool"]),
    "float-string": (Float, "1.5", "input 'scale'", ["input 'scale'", "Float", "str"]),
    "bool-int": (Bool, 1, "input 'flag'", ["input 'flag'", "Bool", "int"]),
    "string-bytes": (String, b"abc", "input 'label'", ["input 'label'", "String", "bytes"]),
    "bytes-string": (Bytes, "abc", "input 'blob'", ["input 'blob'", "Bytes", "str"]),
    "bytes-bad-base64": (Bytes, {"base64": "!!!"}, "input 'blob'", ["input 'blob'", "base64"]),
    "json-nan": (Json, {"a": [math.nan]}, "input 'config'", ["input 'config'", "finite"]),
    "json-key": (Json, {1: "a"}, "input 'config'", ["input 'config'", "keys"]),
    "json-ndarray": (Json, {"a": np.zeros(2)}, "input 'config'", ["input 'config'", "Json"]),
    "vector-rank": (Vector, np.zeros((2, 2)), "input 'v'", ["input 'v'", "(N,)", "(2, 2)"]),
    "vector-strings": (Vector, np.array(["a", "b"]), "input 'v'", ["input 'v'", "numeric"]),
    "matrix-rank": (Matrix, np.zeros(3), "input 'm'", ["input 'm'", "(N, M)", "(3,)"]),
    "matrix-ragged": (Matrix, [[1.0, 2.0], [3.0]], "input 'm'", ["input 'm'"]),
}


@pytest.mark.parametrize("name", sorted(INVALID))
def test_invalid_wire_values_name_location_and_expectation(name: str) -> None:
    spec, tree, where, fragments = INVALID[name]

    with pytest.raises(brass.ValidationError) as info:
        spec.from_wire(tree, where)

    assert info.value.status == 422
    for fragment in fragments:
        assert fragment in info.value.message, (fragment, info.value.message)


def nested(levels: int, leaf: Any, in_dicts: bool = False) -> Any:
    tree = leaf
    for _ in range(levels):
        tree = {"k": tree} if in_dicts else [tree]
    return tree


@pytest.mark.parametrize("in_dicts", [False, True])
def test_json_nested_too_deeply_is_rejected(in_dicts: bool) -> None:
    assert Json.from_wire(nested(64, 1, in_dicts), "input 'config'") == nested(64, 1, in_dicts)
    for levels in (65, 70):
        with pytest.raises(brass.ValidationError, match="input 'config'.*64"):
            Json.from_wire(nested(levels, 1, in_dicts), "input 'config'")


class _Level(enum.IntEnum):
    LOW = 1


def test_json_accepts_subclasses_of_its_types_and_checks_inside_them() -> None:
    value = {"ordered": collections.OrderedDict(a=[np.float64(0.5), _Level.LOW]),
             "flag": True, "none": None}
    assert Json.from_wire(value, "input 'config'") is value
    with pytest.raises(brass.ValidationError, match="finite"):
        Json.from_wire(collections.OrderedDict(a=[np.float64("nan")]), "input 'config'")
    with pytest.raises(brass.ValidationError, match="keys"):
        Json.from_wire([collections.OrderedDict({2: "b"})], "input 'config'")


@pytest.mark.parametrize("value", [(1, 2), {"a": (1,)}, [[{"b": np.int64(3)}]], {"c": b"x"},
                                   [1.0, math.inf]])
def test_json_rejects_what_json_cannot_hold_at_any_depth(value: Any) -> None:
    with pytest.raises(brass.ValidationError, match="input 'config'"):
        Json.from_wire(value, "input 'config'")


@pytest.mark.parametrize(
    ("build", "fragments"),
    [
        (lambda: Pose(position=[math.nan, 0, 0]), ["Pose.position", "finite"]),
        (lambda: Pose(orientation=[0, 0, 0, 3]), ["Pose.orientation", "unit quaternion"]),
        (lambda: Transform(rotation=[1, 1, 1, 1]), ["Transform.rotation", "unit quaternion"]),
        (lambda: PointCloud(xyz=np.zeros((4, 2))), ["PointCloud.xyz", "(N, 3)", "(4, 2)"]),
        (lambda: PointCloud(xyz=np.zeros((2, 2, 3)), intrinsics=intrinsics(4, 3)),
         ["PointCloud.intrinsics", "4×3", "2×2"]),
        (lambda: Mesh(vertices=np.zeros((2, 3)), faces=[[0, 1, 2]]), ["Mesh.faces", "[0, 2)"]),
        (lambda: Image(np.zeros((2, 2, 3), np.uint8), "mono8"), ["Image.data", "mono8"]),
        (lambda: CameraIntrinsics(width=0, height=3, fx=1, fy=1, cx=0, cy=0),
         ["CameraIntrinsics", "positive"]),
    ],
)
def test_constructors_validate_too(build: Callable[[], Any], fragments: list[str]) -> None:
    with pytest.raises(brass.ValidationError) as info:
        build()

    for fragment in fragments:
        assert fragment in info.value.message, (fragment, info.value.message)


def test_organized_cloud_with_matching_intrinsics_is_accepted() -> None:
    cloud = PointCloud(xyz=np.zeros((3, 4, 3), np.float32), intrinsics=intrinsics(4, 3))

    assert cloud.organized and cloud.shape == (3, 4)


def test_unorganized_cloud_ignores_the_image_size_of_its_intrinsics() -> None:
    cloud = PointCloud(xyz=np.zeros((5, 3), np.float32), intrinsics=intrinsics(4, 3))

    assert not cloud.organized and len(cloud) == 5


def test_scalars_convert_numpy_values() -> None:
    assert type(Int.validate(np.int32(3), "x")) is int
    assert type(Float.validate(np.float32(0.5), "x")) is float
    assert type(Float.validate(2, "x")) is float
    assert type(Bool.validate(np.bool_(True), "x")) is bool


# ---------------------------------------------------------------- type names


@pytest.mark.parametrize(
    ("name", "expected"),
    [("Pose", Pose), ("PointCloud", PointCloud), ("Json", Json), ("Pose[...]", ArrayOf(Pose)),
     ("String[...]", ArrayOf(String)), ("Mesh[...]", ArrayOf(Mesh))],
)
def test_parse_type_name(name: str, expected: Any) -> None:
    spec = parse_type_name(name)

    assert spec == expected
    assert spec.type_name == name


def test_class_getitem_builds_arrays() -> None:
    assert Pose[...] == ArrayOf(Pose)
    assert Pose[...].type_name == "Pose[...]"
    with pytest.raises(TypeError):
        Pose[3]


@pytest.mark.parametrize("name", ["Quaternion", "pose", "Pose[]", "Pose[...][...]", "", "int",
                                  "[...]", "PointCloud "])
def test_unknown_type_names_raise_type_error(name: str) -> None:
    with pytest.raises(TypeError, match="unknown type"):
        parse_type_name(name)
