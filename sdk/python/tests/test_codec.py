"""The two codecs of a wire tree (DESIGN.md, "Wire protocol"): binary msgpack with
zero-copy, aligned arrays, and verbose JSON."""

from __future__ import annotations

import base64
import io
import json
import math
import struct
from typing import Any

import msgpack
import numpy as np
import pytest

import brass
from brass import Encoding
from brass._codec import (
    ARRAY_EXT,
    decode,
    decode_binary,
    decode_verbose,
    encode,
    encode_binary,
    encode_verbose,
    encode_verbose_parts,
)

NIL, BIN32 = 0xC0, 0xC6


def keep_ext(code: int, data: bytes) -> msgpack.ExtType:
    return msgpack.ExtType(code, data)


def data_sections(body: bytes) -> list[tuple[int, int]]:
    """(offset, length) of each array's data, read with plain msgpack and no Brass code."""
    unpacker = msgpack.Unpacker(raw=False, ext_hook=keep_ext)
    unpacker.feed(body)
    unpacker.unpack()
    position = unpacker.tell()
    sections = []
    while position < len(body):
        if body[position] == NIL:
            position += 1
            continue
        assert body[position] == BIN32, f"byte {position}: {body[position]:#x}"
        (length,) = struct.unpack_from(">I", body, position + 1)
        sections.append((position + 5, length))
        position += 5 + length
    return sections


def array_header(dtype: Any, shape: Any, index: int = 0) -> msgpack.ExtType:
    return msgpack.ExtType(ARRAY_EXT, msgpack.packb([dtype, shape, index]))


def hand_made_body(tree: Any, *blobs: bytes) -> bytes:
    """A binary body built without encode_binary, for malformed headers."""
    parts = [msgpack.packb(tree, use_bin_type=True)]
    for blob in blobs:
        parts.append(bytes([BIN32]) + struct.pack(">I", len(blob)) + blob)
    return b"".join(parts)


def array_tree() -> dict[str, Any]:
    return {
        "xyz": np.arange(21, dtype=np.float32).reshape(7, 3),
        "nested": [{"mask": np.array([True, False, True])},
                   {"ids": np.arange(5, dtype=np.int16), "label": "x"}],
        "rgb": np.arange(9, dtype=np.uint8).reshape(3, 3),
        "scalar": np.array(2.5),
        "empty": 1,
    }


def assert_same_tree(expected: Any, actual: Any) -> None:
    if isinstance(expected, np.ndarray):
        assert isinstance(actual, np.ndarray)
        assert actual.dtype.name == expected.dtype.name
        assert actual.shape == expected.shape
        np.testing.assert_array_equal(actual, expected)
    elif isinstance(expected, dict):
        assert isinstance(actual, dict) and actual.keys() == expected.keys()
        for key in expected:
            assert_same_tree(expected[key], actual[key])
    elif isinstance(expected, list):
        assert isinstance(actual, list) and len(actual) == len(expected)
        for a, b in zip(expected, actual):
            assert_same_tree(a, b)
    else:
        assert type(actual) is type(expected) and actual == expected


# ---------------------------------------------------------------- binary: zero copy


@pytest.mark.parametrize("wrap", [bytes, bytearray, memoryview], ids=lambda w: w.__name__)
def test_decoded_array_is_a_read_only_view_of_the_body(wrap: Any) -> None:
    raw = encode_binary({"xyz": np.arange(300, dtype=np.float32).reshape(100, 3)})
    body = wrap(raw)

    xyz = decode_binary(body)["xyz"]

    assert np.shares_memory(xyz, np.frombuffer(body, np.uint8))
    assert not xyz.flags.writeable
    with pytest.raises(ValueError):
        xyz[0, 0] = 1.0
    assert xyz.tolist() == np.arange(300, dtype=np.float32).reshape(100, 3).tolist()


def test_every_array_of_a_tree_is_a_view_of_the_body() -> None:
    body = encode_binary(array_tree())
    whole = np.frombuffer(body, np.uint8)

    tree = decode_binary(body)

    for array in (tree["xyz"], tree["nested"][0]["mask"], tree["nested"][1]["ids"],
                  tree["rgb"], tree["scalar"]):
        assert np.shares_memory(array, whole)


def test_array_data_is_16_byte_aligned_in_the_body() -> None:
    arrays = [np.arange(n, dtype=dtype) for n, dtype in
              [(7, np.uint8), (3, np.float64), (5, np.int16), (1, np.uint8), (13, np.float32)]]
    body = encode_binary({"arrays": arrays, "padding": "x" * 3})

    sections = data_sections(body)

    assert len(sections) == len(arrays)
    for (offset, length), array in zip(sections, arrays):
        assert offset % 16 == 0, sections
        assert body[offset:offset + length] == array.tobytes()


def test_decoded_arrays_are_aligned_in_memory() -> None:
    # Aligned data offsets make each view aligned when the body buffer itself is.
    body = encode_binary({"a": np.arange(3, dtype=np.uint8), "b": np.arange(3.0)})
    base = np.frombuffer(body, np.uint8).ctypes.data

    tree = decode_binary(body)

    for array in tree.values():
        assert (array.ctypes.data - base) % 16 == 0


def test_binary_stream_is_readable_by_any_msgpack_library() -> None:
    xyz = np.arange(6, dtype=np.float32).reshape(2, 3)
    body = encode_binary({"xyz": xyz, "label": "a"})

    objects = list(msgpack.Unpacker(io.BytesIO(body), raw=False, ext_hook=keep_ext))

    head, rest = objects[0], objects[1:]
    assert head["label"] == "a"
    assert head["xyz"].code == ARRAY_EXT
    assert msgpack.unpackb(head["xyz"].data) == ["float32", [2, 3], 0]
    assert [o for o in rest if o is not None] == [xyz.tobytes()]


# ---------------------------------------------------------------- binary: values


@pytest.mark.parametrize("dtype", [">f8", ">i4", ">u2", ">f4", ">i8"])
def test_big_endian_arrays_are_sent_little_endian(dtype: str) -> None:
    array = (np.arange(12) * 1000 + 7).astype(dtype).reshape(3, 4)
    little = array.astype(np.dtype(dtype).newbyteorder("<"))

    body = encode_binary({"a": array})
    decoded = decode_binary(body)["a"]
    (offset, length), = data_sections(body)

    assert body[offset:offset + length] == little.tobytes()
    assert decoded.dtype == little.dtype and decoded.dtype.byteorder in ("<", "=")
    np.testing.assert_array_equal(decoded, array)


def test_big_endian_arrays_in_verbose_json_are_little_endian() -> None:
    array = np.arange(4, dtype=">i4")

    wire = json.loads(encode_verbose({"a": array}))["a"]
    decoded = decode_verbose(encode_verbose({"a": array}))["a"]

    assert wire["dtype"] == "int32"
    assert base64.b64decode(wire["data"]) == array.astype("<i4").tobytes()
    np.testing.assert_array_equal(decoded, array)


def test_nested_structures_with_several_arrays_decode_correctly() -> None:
    tree = array_tree()

    assert_same_tree(tree, decode_binary(encode_binary(tree)))


def test_non_contiguous_arrays_are_encoded_by_value() -> None:
    base = np.arange(24, dtype=np.float64).reshape(4, 6)
    tree = {"strided": base[:, ::2], "fortran": np.asfortranarray(base), "t": base.T}

    assert_same_tree(tree, decode_binary(encode_binary(tree)))
    assert_same_tree(tree, decode_verbose(encode_verbose(tree)))


@pytest.mark.parametrize("dtype", ["bool", "int8", "int16", "int32", "int64", "uint8", "uint16",
                                   "uint32", "uint64", "float16", "float32", "float64"])
def test_every_allowed_dtype_round_trips(dtype: str) -> None:
    array = (np.arange(6) % 2 if dtype == "bool" else np.arange(6)).astype(dtype).reshape(2, 3)

    assert_same_tree({"a": array}, decode_binary(encode_binary({"a": array})))
    assert_same_tree({"a": array}, decode_verbose(encode_verbose({"a": array})))


@pytest.mark.parametrize(("encoder", "decoder"), [(encode_binary, decode_binary),
                                                  (encode_verbose, decode_verbose)],
                         ids=["binary", "verbose"])
def test_empty_arrays_round_trip(encoder: Any, decoder: Any) -> None:
    # An empty cloud (every point filtered out) or a mesh without faces must still travel.
    tree = {"xyz": np.zeros((0, 3), np.float32), "faces": np.zeros((0, 3), np.int64),
            "ids": np.zeros(0, np.uint8), "after": np.arange(3.0)}

    assert_same_tree(tree, decoder(encoder(tree)))


def test_scalars_bytes_strings_and_none_pass_through() -> None:
    tree = {"int": -(2**40), "float": 0.1, "str": "ünïcode ✓", "bytes": b"\x00\xff\x10",
            "none": None, "true": True, "false": False, "list": [1, "a", None, [2.5]],
            "map": {"k": {"k2": []}}}

    assert_same_tree(tree, decode_binary(encode_binary(tree)))


@pytest.mark.parametrize("value", [None, 3, "text", b"raw", [], {}])
def test_top_level_non_dict_trees_pass_through(value: Any) -> None:
    assert decode_binary(encode_binary(value)) == value


def test_numpy_scalars_are_sent_as_python_values() -> None:
    tree = {"f": np.float32(0.5), "i": np.int64(7), "b": np.bool_(True)}

    for decoded in (decode_binary(encode_binary(tree)), decode_verbose(encode_verbose(tree))):
        assert decoded == {"f": 0.5, "i": 7, "b": True}
        assert type(decoded["i"]) is int and type(decoded["b"]) is bool


@pytest.mark.parametrize("encoder", [encode_binary, encode_verbose])
def test_unsupported_arrays_and_objects_are_refused_by_encode(encoder: Any) -> None:
    with pytest.raises(TypeError, match="complex128"):
        encoder({"a": np.zeros(2, np.complex128)})
    with pytest.raises(TypeError):
        encoder({"a": np.array(["x"], dtype=object)})
    with pytest.raises(TypeError):
        encoder({"a": object()})


# ---------------------------------------------------------------- binary: malformed bodies


@pytest.mark.parametrize("body", [b"\xc1", b"\xc1\x00\x01", b"\x81\xc1\x01"],
                         ids=["reserved-byte", "reserved-byte-then-data", "reserved-key"])
def test_malformed_msgpack_is_bad_request(body: bytes) -> None:
    with pytest.raises(brass.BadRequest, match="binary body"):
        decode_binary(body)


def test_empty_body_is_bad_request() -> None:
    with pytest.raises(brass.BadRequest):
        decode_binary(b"")


def test_truncated_head_is_bad_request() -> None:
    body = encode_binary({"label": "x" * 100, "xyz": np.zeros((4, 3), np.float32)})

    with pytest.raises(brass.BadRequest, match="truncated"):
        decode_binary(body[:20])


@pytest.mark.parametrize("cut", [1, 5, 47])
def test_truncated_array_data_is_bad_request(cut: int) -> None:
    body = encode_binary({"xyz": np.zeros((4, 3), np.float32)})

    with pytest.raises(brass.BadRequest):
        decode_binary(body[:-cut])


def test_missing_array_data_is_bad_request() -> None:
    body = hand_made_body({"xyz": array_header("float32", [2, 3])})

    with pytest.raises(brass.BadRequest, match="missing the data"):
        decode_binary(body)


def test_array_byte_count_must_match_dtype_and_shape() -> None:
    body = hand_made_body({"xyz": array_header("float32", [2, 3])}, bytes(20))

    with pytest.raises(brass.ValidationError) as info:
        decode_binary(body)

    assert "24" in info.value.message and "20" in info.value.message
    assert "float32" in info.value.message


@pytest.mark.parametrize("dtype", ["object", "complex128", "float128", "<f4", "banana", 3, None])
def test_dtype_outside_the_allowed_set_is_a_validation_error(dtype: Any) -> None:
    body = hand_made_body({"a": array_header(dtype, [2])}, bytes(16))

    with pytest.raises(brass.ValidationError, match="dtype"):
        decode_binary(body)


@pytest.mark.parametrize("shape", [[-1], [2, -3], [True], [1.5], "2", [2] * 33, None])
def test_bad_shapes_are_validation_errors(shape: Any) -> None:
    body = hand_made_body({"a": array_header("uint8", shape)}, bytes(2))

    with pytest.raises(brass.ValidationError, match="shape"):
        decode_binary(body)


def test_array_index_out_of_order_is_bad_request() -> None:
    body = hand_made_body({"a": array_header("uint8", [1], index=1)}, bytes(1))

    with pytest.raises(brass.BadRequest, match="index"):
        decode_binary(body)


def test_unknown_ext_type_is_bad_request() -> None:
    body = msgpack.packb({"a": msgpack.ExtType(7, b"x")})

    with pytest.raises(brass.BadRequest, match="ext type 7"):
        decode_binary(body)


def test_malformed_array_header_is_bad_request() -> None:
    body = msgpack.packb({"a": msgpack.ExtType(ARRAY_EXT, b"\x91\x01")})

    with pytest.raises(brass.BadRequest, match="array header"):
        decode_binary(body)


@pytest.mark.parametrize("garbage", [b"\x00", b"\xc0", b"\x01\x02\x03", b"\xc6\x00\x00\x00\x00"])
def test_trailing_garbage_is_bad_request(garbage: bytes) -> None:
    with_arrays = encode_binary({"xyz": np.zeros((4, 3), np.float32)})
    without = encode_binary({"label": "x"})

    for body in (with_arrays + garbage, without + garbage):
        with pytest.raises(brass.BadRequest, match="unexpected bytes"):
            decode_binary(body)


# ---------------------------------------------------------------- verbose JSON


def test_verbose_array_objects_decode_to_arrays() -> None:
    data = base64.b64encode(np.arange(4, dtype="<f4").tobytes()).decode()
    body = json.dumps({"m": {"dtype": "float32", "shape": [2, 2], "data": data},
                       "other": {"dtype": "x", "shape": 1}})

    tree = decode_verbose(body.encode())

    assert tree["m"].dtype == np.float32 and tree["m"].shape == (2, 2)
    assert tree["m"].tolist() == [[0.0, 1.0], [2.0, 3.0]]
    assert tree["other"] == {"dtype": "x", "shape": 1}  # not an array: left as an object


def test_verbose_encodes_arrays_and_bytes_as_documented() -> None:
    tree = json.loads(encode_verbose({"a": np.arange(3, dtype=np.uint16), "b": b"\x01\x02"}))

    assert tree["a"] == {"dtype": "uint16", "shape": [3],
                         "data": base64.b64encode(np.arange(3, dtype="<u2").tobytes()).decode()}
    assert tree["b"] == {"base64": base64.b64encode(b"\x01\x02").decode()}


def test_verbose_parts_hold_the_base64_text_apart_from_the_json() -> None:
    array, blob = np.arange(6, dtype="<f4").reshape(2, 3), b"\x00\xff" * 50

    parts = encode_verbose_parts({"x": [array, {"b": blob}], "s": "text"})

    assert base64.b64encode(array.tobytes()) in parts
    assert base64.b64encode(blob) in parts
    assert json.loads(b"".join(parts)) == json.loads(encode_verbose(
        {"x": [array, {"b": blob}], "s": "text"}))


def test_a_string_that_holds_the_splice_marker_is_encoded_as_it_is(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("brass._codec.secrets.token_hex", lambda _: "m" * 24)
    tree = {"a": np.arange(4, dtype=np.int32), "s": "m" * 24, "t": f"x{'m' * 24}y"}

    decoded = decode_verbose(encode_verbose(tree))

    assert decoded["s"] == "m" * 24 and decoded["t"] == f"x{'m' * 24}y"
    np.testing.assert_array_equal(decoded["a"], tree["a"])


def test_verbose_round_trip_of_nested_arrays() -> None:
    tree = array_tree()

    assert_same_tree(tree, decode_verbose(encode_verbose(tree)))


def test_verbose_arrays_may_hold_nan() -> None:
    array = np.array([np.nan, 1.0, np.inf], np.float32)

    decoded = decode_verbose(encode_verbose({"a": array}))["a"]

    np.testing.assert_array_equal(decoded, array)


def test_verbose_invalid_base64_is_bad_request() -> None:
    body = json.dumps({"a": {"dtype": "uint8", "shape": [3], "data": "not base64!"}})

    with pytest.raises(brass.BadRequest, match="base64"):
        decode_verbose(body.encode())


def test_verbose_array_byte_count_must_match() -> None:
    data = base64.b64encode(bytes(5)).decode()
    body = json.dumps({"a": {"dtype": "float32", "shape": [2], "data": data}})

    with pytest.raises(brass.ValidationError, match="8 bytes"):
        decode_verbose(body.encode())


@pytest.mark.parametrize(("dtype", "shape"), [("object", [1]), ("complex64", [1]),
                                              ("uint8", [-1]), ("uint8", "1"), (7, [1])])
def test_verbose_bad_array_headers_are_validation_errors(dtype: Any, shape: Any) -> None:
    body = json.dumps({"a": {"dtype": dtype, "shape": shape, "data": "AA=="}})

    with pytest.raises(brass.ValidationError):
        decode_verbose(body.encode())


@pytest.mark.parametrize("body", [b"{", b"{'a': 1}", b"[1,]", b"\xff\xfe", b""])
def test_verbose_malformed_json_is_bad_request(body: bytes) -> None:
    with pytest.raises(brass.BadRequest, match="JSON"):
        decode_verbose(body)


def test_verbose_deep_nesting_is_bad_request() -> None:
    with pytest.raises(brass.BadRequest):
        decode_verbose(b"[" * 100_000 + b"]" * 100_000)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_verbose_encode_rejects_non_finite_floats(value: float) -> None:
    with pytest.raises(ValueError):
        encode_verbose({"x": [1.0, value]})


def test_verbose_accepts_nested_lists() -> None:
    assert decode_verbose(b'{"xyz": [[0, 0, 1], [1, 2, 3]]}') == {"xyz": [[0, 0, 1], [1, 2, 3]]}


# ---------------------------------------------------------------- encodings


@pytest.mark.parametrize(
    ("content_type", "expected"),
    [
        ("application/x-brass-msgpack", Encoding.BINARY),
        ("application/msgpack", Encoding.BINARY),
        ("application/x-msgpack", Encoding.BINARY),
        ("Application/X-Brass-Msgpack; charset=binary", Encoding.BINARY),
        ("application/json", Encoding.VERBOSE),
        ("application/json; charset=utf-8", Encoding.VERBOSE),
        (" APPLICATION/JSON ", Encoding.VERBOSE),
        (None, Encoding.VERBOSE),
        ("", Encoding.VERBOSE),
    ],
)
def test_encoding_from_content_type(content_type: str | None, expected: Encoding) -> None:
    assert Encoding.from_content_type(content_type) is expected


@pytest.mark.parametrize("content_type", ["text/plain", "application/xml",
                                          "multipart/form-data; boundary=x", "json"])
def test_unknown_content_type_is_bad_request(content_type: str) -> None:
    with pytest.raises(brass.BadRequest) as info:
        Encoding.from_content_type(content_type)

    assert repr(content_type) in info.value.message


def test_encoding_from_name() -> None:
    assert Encoding.from_name("binary") is Encoding.BINARY
    assert Encoding.from_name("msgpack") is Encoding.BINARY
    assert Encoding.from_name("verbose") is Encoding.VERBOSE
    assert Encoding.from_name("json") is Encoding.VERBOSE
    assert Encoding.from_name("application/json") is Encoding.VERBOSE
    with pytest.raises(brass.BadRequest, match="'xml'"):
        Encoding.from_name("xml")


@pytest.mark.parametrize("encoding", list(Encoding))
def test_encode_and_decode_dispatch_on_the_encoding(encoding: Encoding) -> None:
    tree = {"a": np.arange(3, dtype=np.int32), "b": b"\x01", "c": "x"}

    body = encode(tree, encoding)
    decoded = decode(bytearray(body), encoding)

    assert body == (encode_binary(tree) if encoding is Encoding.BINARY
                    else encode_verbose(tree))
    np.testing.assert_array_equal(decoded["a"], tree["a"])
    assert decoded["c"] == "x"
    # Verbose JSON keeps bytes as {"base64": ...}; Bytes.from_wire reads that form.
    assert decoded["b"] == (b"\x01" if encoding is Encoding.BINARY
                            else {"base64": base64.b64encode(b"\x01").decode()})
