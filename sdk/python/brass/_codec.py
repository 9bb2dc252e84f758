"""The two encodings of a wire tree (dicts, lists, scalars, bytes and ndarrays).

Binary (``application/x-brass-msgpack``) is a msgpack *stream*: first the tree, in which each
ndarray is ext type 1 holding ``[dtype, shape, index]``, then each array's raw little-endian
bytes as one msgpack ``bin32`` object, in index order, preceded by ``nil`` padding bytes so
that the data starts 16-byte aligned. Any msgpack library can read the stream; our decoder
does not copy array bytes: each array is a read-only ``np.frombuffer`` view of the received
body. (A plain ext type holding the bytes would be copied by every msgpack unpacker.)

Verbose (``application/json``) writes an ndarray as ``{"dtype", "shape", "data"}`` with
base64 data, bytes as ``{"base64": ...}``; on the way in, nested lists are accepted wherever
an array is expected, so a person can write a call by hand with curl. The base64 text of
arrays and bytes is spliced into the JSON of the rest of the tree rather than passed through
``json.dumps`` (which scans every character of a string for escapes: 15 ms for a 640×480
cloud, against 0.3 ms for the base64 itself with ``pybase64``).
"""

from __future__ import annotations

import json
import secrets
import struct
from typing import Any

import msgpack
import numpy as np
import pybase64

from ._encoding import Encoding
from ._exceptions import BadRequest, ValidationError

ARRAY_EXT = 1
_ALIGN = 16
_BIN32 = 0xC6
_NIL = 0xC0
_HEAD_CHUNK = 16384
MAX_NDIM = 32
ALLOWED_DTYPES = frozenset({"bool", "int8", "int16", "int32", "int64", "uint8", "uint16",
                            "uint32", "uint64", "float16", "float32", "float64"})


# ---------------------------------------------------------------- binary


def encode_binary(tree: Any) -> bytes:
    return b"".join(encode_binary_parts(tree))


def encode_binary_parts(tree: Any) -> list[bytes | memoryview]:
    """The binary encoding as a list of buffers (arrays not copied), for writers that can
    send them as they are (``os.writev``)."""
    arrays: list[np.ndarray] = []

    def default(obj: Any) -> Any:
        if isinstance(obj, np.ndarray):
            array = _little_endian(obj)
            arrays.append(array)
            meta = msgpack.packb([array.dtype.name, list(array.shape), len(arrays) - 1])
            return msgpack.ExtType(ARRAY_EXT, meta)
        if isinstance(obj, np.generic):
            return obj.item()
        raise TypeError(f"cannot encode {type(obj).__name__}")

    head = msgpack.packb(tree, default=default, use_bin_type=True)
    parts: list[bytes | memoryview] = [head]
    offset = len(head)
    for array in arrays:
        pad = (-(offset + 5)) % _ALIGN
        parts.append(bytes([_NIL]) * pad + struct.pack(">BI", _BIN32, array.nbytes))
        parts.append(_raw_bytes(array))
        offset += pad + 5 + array.nbytes
    return parts


def _little_endian(array: np.ndarray) -> np.ndarray:
    if array.dtype.name not in ALLOWED_DTYPES:
        raise TypeError(f"arrays of dtype {array.dtype} cannot be sent; use one of "
                        f"{sorted(ALLOWED_DTYPES)}")
    if array.dtype.byteorder == ">":
        return array.astype(array.dtype.newbyteorder("<"))
    return array


def _raw_bytes(array: np.ndarray) -> memoryview:
    """The array's bytes in C order, without a copy when it is contiguous already."""
    return memoryview(np.ascontiguousarray(array).reshape(-1).view(np.uint8))  # type: ignore[arg-type]


def decode_binary(body: bytes | bytearray | memoryview) -> Any:
    """The tree of a binary body; arrays are read-only views into ``body``."""
    buffer = memoryview(body).cast("B") if not isinstance(body, bytes) else body
    metas: list[tuple[str, tuple[int, ...], int]] = []

    def ext_hook(code: int, data: bytes) -> Any:
        if code != ARRAY_EXT:
            raise BadRequest(f"binary body: unknown msgpack ext type {code}")
        placeholder = _ArraySlot(*_array_meta(data, len(metas)))
        metas.append((placeholder.dtype, placeholder.shape, placeholder.index))
        return placeholder

    tree, position = _unpack_head(buffer, ext_hook)
    arrays = []
    for dtype, shape, _ in metas:
        array, position = _read_array(buffer, position, dtype, shape)
        arrays.append(array)
    if position != len(buffer):
        raise BadRequest(f"binary body: {len(buffer) - position} unexpected bytes after the "
                         "last array")
    return _fill(tree, arrays) if arrays else tree


def _unpack_head(buffer: Any, ext_hook: Any) -> tuple[Any, int]:
    """The first msgpack object of ``buffer`` and where it ends. Fed in growing chunks so
    that the array bytes after the head are never copied into the unpacker."""
    unpacker = msgpack.Unpacker(ext_hook=ext_hook, raw=False, strict_map_key=True,
                                max_buffer_size=max(len(buffer), 1))
    fed, chunk = 0, _HEAD_CHUNK
    while True:
        unpacker.feed(buffer[fed:fed + chunk])
        fed = min(fed + chunk, len(buffer))
        try:
            return unpacker.unpack(), unpacker.tell()
        except msgpack.OutOfData:
            if fed >= len(buffer):
                raise BadRequest("binary body: truncated msgpack") from None
            chunk *= 4
        except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError,
                msgpack.StackError) as exc:
            raise BadRequest(f"binary body: malformed msgpack ({exc})") from None


class _ArraySlot:
    __slots__ = ("dtype", "index", "shape")

    def __init__(self, dtype: str, shape: tuple[int, ...], index: int) -> None:
        self.dtype, self.shape, self.index = dtype, shape, index


def _array_meta(data: bytes, expected_index: int) -> tuple[str, tuple[int, ...], int]:
    try:
        dtype, shape, index = msgpack.unpackb(data)
    except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError,
            msgpack.StackError):
        raise BadRequest("binary body: malformed array header") from None
    if not isinstance(dtype, str) or dtype not in ALLOWED_DTYPES:
        raise ValidationError(f"binary body: array dtype {dtype!r} is not one of "
                              f"{sorted(ALLOWED_DTYPES)}")
    if (not isinstance(shape, list) or len(shape) > MAX_NDIM
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                       for s in shape)):
        raise ValidationError(f"binary body: array shape {shape!r} must be a list of at most "
                              f"{MAX_NDIM} non-negative integers")
    if index != expected_index:
        raise BadRequest(f"binary body: array index {index!r}, expected {expected_index}")
    return dtype, tuple(shape), index


def _read_array(buffer: Any, position: int, dtype: str,
                shape: tuple[int, ...]) -> tuple[np.ndarray, int]:
    while position < len(buffer) and buffer[position] == _NIL:
        position += 1
    if position + 5 > len(buffer) or buffer[position] != _BIN32:
        raise BadRequest("binary body: missing the data of an array (expected bin32)")
    (length,) = struct.unpack_from(">I", buffer, position + 1)
    start = position + 5
    if start + length > len(buffer):
        raise BadRequest(f"binary body: array data declares {length} bytes but only "
                         f"{len(buffer) - start} follow")
    itemsize = np.dtype(dtype).itemsize
    count = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if count * itemsize != length:
        raise ValidationError(f"binary body: array of dtype {dtype} and shape {list(shape)} "
                              f"needs {count * itemsize} bytes, got {length}")
    array = np.frombuffer(buffer, dtype=np.dtype(dtype).newbyteorder("<"), count=count,
                          offset=start).reshape(shape)
    array.flags.writeable = False  # a view of the caller's buffer, whatever its kind
    return array, start + length


def _fill(tree: Any, arrays: list[np.ndarray]) -> Any:
    if isinstance(tree, _ArraySlot):
        return arrays[tree.index]
    if isinstance(tree, dict):
        return {k: _fill(v, arrays) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_fill(v, arrays) for v in tree]
    return tree


# ---------------------------------------------------------------- verbose


def encode_verbose(tree: Any) -> bytes:
    return b"".join(encode_verbose_parts(tree))


def encode_verbose_parts(tree: Any) -> list[bytes]:
    """The verbose encoding as a list of buffers: the JSON of the tree with each array's and
    bytes value's base64 text as a part of its own, not copied into a Python string (but
    for the rare tree with a string that holds the marker: that one is encoded whole)."""
    blobs: list[bytes] = []
    marker = secrets.token_hex(12)  # stands for a blob in the JSON text

    def spliced(obj: Any) -> Any:
        if isinstance(obj, np.generic):
            return obj.item()
        head, key, blob = _blob_object(obj)
        blobs.append(blob)
        return {**head, key: marker}

    text = json.dumps(tree, default=spliced, separators=(",", ":"), allow_nan=False)
    if not blobs:
        return [text.encode()]
    pieces = text.encode().split(marker.encode())
    if len(pieces) != len(blobs) + 1:  # a string of the tree holds the marker: no splicing
        return [json.dumps(tree, default=_spelled_out, separators=(",", ":"),
                           allow_nan=False).encode()]
    parts = [pieces[0]]
    for blob, piece in zip(blobs, pieces[1:]):
        parts += (blob, piece)
    return parts


def _spelled_out(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    head, key, blob = _blob_object(obj)
    return {**head, key: blob.decode()}


def _blob_object(obj: Any) -> tuple[dict[str, Any], str, bytes]:
    """The JSON object of an array or bytes value without its base64 text, the key that the
    text goes under, and the text."""
    if isinstance(obj, np.ndarray):
        array = _little_endian(obj)
        return ({"dtype": array.dtype.name, "shape": list(array.shape)}, "data",
                pybase64.b64encode(_raw_bytes(array)))
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return {}, "base64", pybase64.b64encode(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def decode_verbose(body: bytes | str) -> Any:
    try:
        tree = json.loads(body, object_hook=_json_object)
    except RecursionError:
        raise BadRequest("JSON body: nested too deeply") from None
    except (ValueError, UnicodeDecodeError) as exc:
        if isinstance(exc, ValidationError):
            raise
        raise BadRequest(f"JSON body: malformed JSON ({exc})") from None
    return tree


def _json_object(obj: dict[str, Any]) -> Any:
    if obj.keys() == {"dtype", "shape", "data"} and isinstance(obj["data"], str):
        return _json_array(obj)
    return obj


def _json_array(obj: dict[str, Any]) -> np.ndarray:
    dtype, shape = obj["dtype"], obj["shape"]
    if not isinstance(dtype, str) or dtype not in ALLOWED_DTYPES:
        raise ValidationError(f"array dtype {dtype!r} is not one of {sorted(ALLOWED_DTYPES)}")
    if (not isinstance(shape, list) or len(shape) > MAX_NDIM
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                       for s in shape)):
        raise ValidationError(f"array shape {shape!r} must be a list of non-negative integers")
    try:
        raw = pybase64.b64decode(obj["data"], validate=True)
    except ValueError:
        raise BadRequest("array 'data' is not valid base64") from None
    count = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if count * np.dtype(dtype).itemsize != len(raw):
        raise ValidationError(f"array of dtype {dtype} and shape {shape} needs "
                              f"{count * np.dtype(dtype).itemsize} bytes, got {len(raw)}")
    return np.frombuffer(raw, dtype=np.dtype(dtype).newbyteorder("<")).reshape(shape)


# ---------------------------------------------------------------- either


def encode(tree: Any, encoding: Encoding) -> bytes:
    return encode_binary(tree) if encoding is Encoding.BINARY else encode_verbose(tree)


def decode(body: bytes | bytearray | memoryview, encoding: Encoding) -> Any:
    if encoding is Encoding.BINARY:
        return decode_binary(body)
    return decode_verbose(bytes(body) if not isinstance(body, bytes) else body)
