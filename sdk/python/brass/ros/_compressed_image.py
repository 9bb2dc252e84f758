"""``sensor_msgs/CompressedImage`` (JPEG or PNG, as ``image_transport`` publishes it) ↔
``Image``, with OpenCV.

``format`` is either the bare container (``jpeg``, ``png``) or image_transport's
``"<encoding>; <jpeg|png> compressed <target>"``: the part before ``;`` is the encoding of
the image that was compressed, and decoding gives it back (an ``rgb8`` image was compressed
as BGR and returns as ``rgb8``). Without it, colour images decode as ``bgr8`` (OpenCV's
order) and grey ones as ``mono8`` or ``mono16``. The container named must match the bytes.

PNG is lossless, so an Image survives PNG exactly; JPEG is lossy, so only decoding is exact
(the same bytes always give the same pixels). ``compressedDepth`` (the depth transport with
its own header) is not supported: send the raw 16UC1 or 32FC1 Image.
"""

from __future__ import annotations

from enum import Enum
from typing import Any

import numpy as np

from .._exceptions import BrassError, PayloadTooLarge, ValidationError
from .._types import Image
from ._messages import RosFormat, build, header

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
_SIGNATURES = {"png": b"\x89PNG\r\n\x1a\n", "jpeg": b"\xff\xd8\xff"}
MAX_PIXELS = 1 << 26  # 64 Mpx: a few kB of PNG must not unpack into gigabytes
_JPEG_FRAME_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_GREY = {"mono8", "8UC1", "mono16", "16UC1"}
_COLOUR = {"rgb8", "bgr8", "rgba8", "bgra8"}


class Compression(str, Enum):
    PNG = "png"
    JPEG = "jpeg"


def _cv2() -> Any:
    try:
        import cv2
    except ImportError:
        raise BrassError("CompressedImage needs OpenCV: pip install 'brass[ros]' "
                              "(opencv-python-headless)") from None
    return cv2


def _parse_format(text: str, where: str) -> tuple[Compression, str | None]:
    original, sep, rest = text.partition(";")
    words = (rest if sep else original).split()
    if "compressedDepth" in words:
        raise ValidationError(f"{where}.format: {text!r} is the compressedDepth transport, "
                              "which Brass does not read; send the raw 16UC1 or 32FC1 Image")
    container = words[0].lower() if words else ""
    container = "jpeg" if container == "jpg" else container
    if container not in {c.value for c in Compression}:
        raise ValidationError(f"{where}.format: {text!r} names no known compression; expected "
                              "'jpeg', 'png' or \"<encoding>; <jpeg|png> compressed ...\"")
    encoding = original.strip() if sep else None
    if encoding is not None and encoding not in _GREY | _COLOUR:
        raise ValidationError(f"{where}.format: encoding {encoding!r} cannot be compressed as "
                              f"{container}; expected one of {sorted(_GREY | _COLOUR)}")
    return Compression(container), encoding


def compressed_image_from_ros(message: Any, where: str = "CompressedImage") -> Image:
    """The ``Image`` in a CompressedImage message."""
    cv2 = _cv2()
    compression, original = _parse_format(str(message.format), where)
    raw = np.frombuffer(message.data, dtype=np.uint8) if not isinstance(
        message.data, np.ndarray) else message.data.reshape(-1).view(np.uint8)
    signature = _SIGNATURES[compression.value]
    if raw[:len(signature)].tobytes() != signature:
        found = next((name for name, sig in _SIGNATURES.items()
                      if raw[:len(sig)].tobytes() == sig), "unrecognised bytes")
        raise ValidationError(f"{where}.data: format says {compression.value}, but the data "
                              f"is {found}")
    _check_declared_size(raw.tobytes()[:65536], compression, where)
    decoded = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise ValidationError(f"{where}.data: {raw.size} bytes are not a decodable "
                              f"{compression.value} image (truncated or corrupt)")
    return _as_image(decoded, original, where)


def _check_declared_size(head: bytes, compression: Compression, where: str) -> None:
    """Refuse an image whose header declares more than ``MAX_PIXELS`` before decoding it."""
    size = _png_size(head) if compression is Compression.PNG else _jpeg_size(head)
    if size is not None and size[0] * size[1] > MAX_PIXELS:
        raise PayloadTooLarge(f"{where}.data: a {size[0]}×{size[1]} {compression.value} is over "
                              f"the limit of {MAX_PIXELS} pixels")


def _png_size(head: bytes) -> tuple[int, int] | None:
    if len(head) < 24 or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def _jpeg_size(head: bytes) -> tuple[int, int] | None:
    """Width and height from the first start-of-frame segment, walking the markers."""
    position = 2
    while position + 9 <= len(head) and head[position] == 0xFF:
        marker = head[position + 1]
        length = int.from_bytes(head[position + 2:position + 4], "big")
        if marker in _JPEG_FRAME_MARKERS:
            return (int.from_bytes(head[position + 7:position + 9], "big"),
                    int.from_bytes(head[position + 5:position + 7], "big"))
        position += 2 + length
    return None


def _as_image(decoded: np.ndarray, original: str | None, where: str) -> Image:
    cv2 = _cv2()
    if decoded.ndim == 2 or decoded.shape[2] == 1:
        grey = decoded.reshape(decoded.shape[0], decoded.shape[1])
        return Image(data=grey, encoding="mono16" if grey.dtype == np.uint16 else "mono8")
    if decoded.dtype != np.uint8:
        raise ValidationError(f"{where}.data: colour images must be 8-bit, got "
                              f"{decoded.dtype}")
    alpha = decoded.shape[2] == 4
    if original in ("rgb8", "rgba8"):
        code = cv2.COLOR_BGRA2RGBA if alpha else cv2.COLOR_BGR2RGB
        return Image(data=cv2.cvtColor(decoded, code), encoding="rgba8" if alpha else "rgb8")
    return Image(data=decoded, encoding="bgra8" if alpha else "bgr8")


def compressed_image_to_ros(image: Image, fmt: RosFormat = RosFormat.CDR, *,
                            compression: Compression | str = Compression.PNG,
                            jpeg_quality: int = 95, frame: str = "",
                            stamp_ns: int = 0) -> Any:
    """A CompressedImage message of ``image`` in image_transport's format string."""
    cv2 = _cv2()
    kind = Compression(compression)
    if image.encoding == "32FC1" or (kind is Compression.JPEG and image.encoding == "mono16"):
        raise ValidationError(f"image: a {image.encoding} image cannot be compressed as "
                              f"{kind.value}; send the raw Image")
    pixels = np.ascontiguousarray(image.data)
    if image.encoding in ("rgb8", "rgba8"):
        pixels = cv2.cvtColor(pixels, cv2.COLOR_RGBA2BGRA if image.encoding == "rgba8"
                              else cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if kind is Compression.JPEG else []
    ok, encoded = cv2.imencode(".jpg" if kind is Compression.JPEG else ".png", pixels, params)
    if not ok:
        raise ValidationError(f"image: OpenCV could not encode a {image.encoding} image as "
                              f"{kind.value}")
    target = {"rgb8": "bgr8", "rgba8": "bgra8"}.get(image.encoding, image.encoding)
    return build(fmt, COMPRESSED_IMAGE, header=header(fmt, frame, stamp_ns),
                 format=f"{image.encoding}; {kind.value} compressed {target}",
                 data=np.asarray(encoded, dtype=np.uint8).reshape(-1))
