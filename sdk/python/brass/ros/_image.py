"""``sensor_msgs/Image`` ↔ ``Image`` and ``DepthImage``.

ROS encodings read: rgb8, bgr8, rgba8, bgra8, mono8 and 8UC1, mono16 and 16UC1, 32FC1. The
Brass ``Image`` keeps the colour order it was sent in (``8UC1`` arrives as ``mono8``,
``16UC1`` as ``mono16``; pass ``encoding=`` to write those names back). Rows may be padded
(``step`` larger than width × pixel size) and 16- or 32-bit data big-endian; ``step`` and the
data length are checked against the declared size first, so a mismatch is a
``ValidationError`` naming the field.

A depth image follows REP 118: ``32FC1`` in metres (NaN where the sensor saw nothing) or
``16UC1`` in millimetres (0 where it saw nothing). ``DepthImage`` holds float32 metres;
16UC1 values survive the trip to metres and back exactly (every uint16 does).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._exceptions import ValidationError
from .._types import DepthImage, Image
from ._messages import RosFormat, build, header

IMAGE = "sensor_msgs/msg/Image"

# ROS encoding -> (Brass encoding, numpy dtype, channels)
_ENCODINGS: dict[str, tuple[str, str, int]] = {
    "rgb8": ("rgb8", "u1", 3), "bgr8": ("bgr8", "u1", 3), "rgba8": ("rgba8", "u1", 4),
    "bgra8": ("bgra8", "u1", 4), "mono8": ("mono8", "u1", 1), "8UC1": ("mono8", "u1", 1),
    "mono16": ("mono16", "u2", 1), "16UC1": ("mono16", "u2", 1),
    "32FC1": ("32FC1", "f4", 1),
}
_DEPTH_ENCODINGS = ("32FC1", "16UC1", "mono16")
MILLIMETRES_PER_METRE = 1000.0


def pixels(message: Any, where: str = "Image") -> tuple[np.ndarray, str]:
    """The H×W×C pixels of an Image message (a view when rows are unpadded and the byte
    order is native, a copy otherwise) and its ROS encoding."""
    encoding = str(message.encoding)
    if encoding not in _ENCODINGS:
        raise ValidationError(f"{where}.encoding: {encoding!r} is not supported; expected one "
                              f"of {sorted(_ENCODINGS)}")
    _, code, channels = _ENCODINGS[encoding]
    height, width, step = int(message.height), int(message.width), int(message.step)
    pixel = np.dtype(code).itemsize * channels
    if step < width * pixel:
        raise ValidationError(f"{where}.step: {step} bytes cannot hold a row of {width} "
                              f"{encoding} pixels ({width * pixel} bytes)")
    raw = np.frombuffer(message.data, dtype=np.uint8) if not isinstance(
        message.data, np.ndarray) else message.data.reshape(-1).view(np.uint8)
    if raw.size != height * step:
        raise ValidationError(f"{where}.data: {raw.size} bytes, but height × step = {height} × "
                              f"{step} = {height * step}")
    order = ">" if int(message.is_bigendian) and np.dtype(code).itemsize > 1 else "<"
    rows = raw.reshape(height, step)[:, :width * pixel] if height * width else \
        np.zeros((height, width * pixel), np.uint8)
    data = rows.view(order + code).reshape(height, width, channels)
    return (data if order == "<" else data.astype("<" + code)), encoding


def image_from_ros(message: Any, where: str = "Image") -> Image:
    """The ``Image`` in a ``sensor_msgs/Image`` message."""
    data, encoding = pixels(message, where)
    return Image(data=data, encoding=_ENCODINGS[encoding][0])


def image_to_ros(image: Image, fmt: RosFormat = RosFormat.CDR, *, frame: str = "",
                 stamp_ns: int = 0, encoding: str | None = None) -> Any:
    """An Image message of ``image`` (little-endian, unpadded rows); ``encoding`` may name
    a ROS alias of the image's encoding (``16UC1`` for mono16, ``8UC1`` for mono8)."""
    name = encoding or image.encoding
    if _ENCODINGS.get(name, ("",))[0] != image.encoding:
        aliases = sorted(k for k, v in _ENCODINGS.items() if v[0] == image.encoding)
        raise ValidationError(f"encoding: {name!r} cannot carry a {image.encoding} image; "
                              f"use one of {aliases}")
    return _message(fmt, image.data, name, frame, stamp_ns)


def depth_image_from_ros(message: Any, where: str = "Image", *,
                         intrinsics: Any = None) -> DepthImage:
    """The ``DepthImage`` (float32 metres) in a 32FC1 (metres) or 16UC1 (millimetres)
    Image message."""
    if str(message.encoding) not in _DEPTH_ENCODINGS:
        raise ValidationError(f"{where}.encoding: a depth image is 32FC1 (metres) or 16UC1 "
                              f"(millimetres), got {message.encoding!r}")
    data, encoding = pixels(message, where)
    metres = data[:, :, 0]
    if encoding != "32FC1":
        metres = metres.astype(np.float32) / np.float32(MILLIMETRES_PER_METRE)
    return DepthImage(data=metres, intrinsics=intrinsics)


def depth_image_to_ros(depth: DepthImage, fmt: RosFormat = RosFormat.CDR, *,
                       encoding: str = "32FC1", frame: str = "", stamp_ns: int = 0) -> Any:
    """A 32FC1 (metres) or 16UC1 (millimetres, NaN as 0) Image message of ``depth``."""
    if encoding == "32FC1":
        return _message(fmt, depth.data[:, :, None], encoding, frame, stamp_ns)
    if encoding != "16UC1":
        raise ValidationError(f"encoding: a depth image is written as 32FC1 or 16UC1, got "
                              f"{encoding!r}")
    millimetres = np.rint(np.nan_to_num(depth.data, nan=0.0) * MILLIMETRES_PER_METRE)
    if millimetres.size and (millimetres.min() < 0 or millimetres.max() > 65535):
        raise ValidationError(f"depth: 16UC1 holds 0 to 65.535 m, got {np.nanmin(depth.data):g}"
                              f" to {np.nanmax(depth.data):g} m; write 32FC1 instead")
    return _message(fmt, millimetres.astype("<u2")[:, :, None], encoding, frame, stamp_ns)


def _message(fmt: RosFormat, data: np.ndarray, encoding: str, frame: str,
             stamp_ns: int) -> Any:
    height, width = int(data.shape[0]), int(data.shape[1])
    little = np.ascontiguousarray(data, dtype=data.dtype.newbyteorder("<"))
    return build(fmt, IMAGE, header=header(fmt, frame, stamp_ns), height=height, width=width,
                 encoding=encoding, is_bigendian=0,
                 step=width * int(little.shape[2]) * little.dtype.itemsize,
                 data=little.reshape(-1).view(np.uint8))
