"""``sensor_msgs/PointCloud2`` ↔ ``PointCloud``, vectorised: no per-point Python.

Reading checks the declared layout against the bytes before touching a point: every field
must lie inside ``point_step``, ``width`` points must fit in ``row_step``, the data must be
exactly ``height × row_step`` bytes, and the fields Brass reads (x, y, z; rgb, rgba or r, g, b;
normal_x, normal_y, normal_z) must not overlap. A message that fails is a ``ValidationError``
naming the field, never a silently wrong cloud. Then the points are a numpy structured view
of the rows (any field order, padding inside a point or at the end of a row, either byte
order) from which each attribute is copied column by column into a C-contiguous array
(``bench/ros.py``: within about 1.1× of a hand-written numpy view of a known layout).

``height == 1`` is ROS's unorganized cloud (N×3); any other height is organized (H×W×3).
Colour packed in one 4-byte field (FLOAT32 by PCL's convention, or UINT32/INT32) holds
0x00RRGGBB; x, y, z and normals may be FLOAT32 or FLOAT64 (Brass keeps float32). Other
fields (intensity, ring, curvature, ...) are not carried.

Writing uses the compact little-endian layout x, y, z (FLOAT32 at 0, 4, 8), then ``rgb``
(packed, alpha 0), then normal_x, normal_y, normal_z, without padding.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from .._exceptions import ValidationError
from .._types import PointCloud
from ._messages import RosFormat, build, header

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"


class PointFieldType(IntEnum):
    """``sensor_msgs/PointField`` datatypes."""

    INT8 = 1
    UINT8 = 2
    INT16 = 3
    UINT16 = 4
    INT32 = 5
    UINT32 = 6
    FLOAT32 = 7
    FLOAT64 = 8


_NUMPY_CODE = {PointFieldType.INT8: "i1", PointFieldType.UINT8: "u1", PointFieldType.INT16: "i2",
               PointFieldType.UINT16: "u2", PointFieldType.INT32: "i4",
               PointFieldType.UINT32: "u4", PointFieldType.FLOAT32: "f4",
               PointFieldType.FLOAT64: "f8"}
_FLOATS = (PointFieldType.FLOAT32, PointFieldType.FLOAT64)
_PACKED_COLOUR = (PointFieldType.FLOAT32, PointFieldType.UINT32, PointFieldType.INT32)


@dataclass(frozen=True)
class _Field:
    index: int
    name: str
    offset: int
    datatype: PointFieldType
    count: int

    @property
    def size(self) -> int:
        return int(np.dtype(_NUMPY_CODE[self.datatype]).itemsize) * self.count

    def where(self, where: str) -> str:
        return f"{where}.fields[{self.index}] ({self.name!r})"


@dataclass(frozen=True)
class _Layout:
    height: int
    width: int
    point_step: int
    row_step: int
    big_endian: bool
    fields: dict[str, _Field]

    @property
    def order(self) -> str:
        return ">" if self.big_endian else "<"


# ---------------------------------------------------------------- reading


def point_cloud_from_ros(message: Any, where: str = "PointCloud2", *,
                         intrinsics: Any = None, gravity: Any = None) -> PointCloud:
    """The ``PointCloud`` in a PointCloud2 message (rosbags' or rclpy's); ``intrinsics`` and
    ``gravity``, which the message cannot carry, may be attached."""
    layout = _checked_layout(message, where)
    points = _points(message.data, layout)
    xyz = _triple(points, layout, ("x", "y", "z"))
    assert xyz is not None
    return PointCloud(xyz=xyz, rgb=_colour(points, layout),
                      normals=_triple(points, layout, ("normal_x", "normal_y", "normal_z")),
                      intrinsics=intrinsics, gravity=gravity,
                      frame=str(message.header.frame_id))


def _checked_layout(message: Any, where: str) -> _Layout:
    height, width = int(message.height), int(message.width)
    point_step, row_step = int(message.point_step), int(message.row_step)
    fields = _checked_fields(message.fields, point_step, where)
    if height * width and point_step <= 0:
        raise ValidationError(f"{where}.point_step: must be positive for {height}×{width} "
                              f"points, got {point_step}")
    if row_step < width * point_step:
        raise ValidationError(f"{where}.row_step: {row_step} bytes cannot hold width × "
                              f"point_step = {width} × {point_step} = {width * point_step} "
                              "bytes")
    size = _byte_length(message.data)
    if size != height * row_step:
        raise ValidationError(f"{where}.data: {size} bytes, but height × row_step = {height} "
                              f"× {row_step} = {height * row_step}")
    layout = _Layout(height, width, point_step, row_step, bool(message.is_bigendian), fields)
    _check_used_fields(layout, where)
    return layout


def _checked_fields(declared: Any, point_step: int, where: str) -> dict[str, _Field]:
    fields: dict[str, _Field] = {}
    for index, f in enumerate(declared):
        name = str(f.name)
        try:
            datatype = PointFieldType(int(f.datatype))
        except ValueError:
            raise ValidationError(f"{where}.fields[{index}] ({name!r}).datatype: {f.datatype} "
                                  "is not a PointField datatype (1 INT8 ... 8 FLOAT64)") from None
        field = _Field(index, name, int(f.offset), datatype, int(f.count))
        if name in fields:
            raise ValidationError(f"{field.where(where)}: field {name!r} is declared twice")
        if field.offset < 0 or field.offset + field.size > point_step:
            raise ValidationError(f"{field.where(where)}.offset: {field.count} × "
                                  f"{datatype.name} at offset {field.offset} ends at byte "
                                  f"{field.offset + field.size}, past point_step {point_step}")
        fields[name] = field
    return fields


def _check_used_fields(layout: _Layout, where: str) -> None:
    missing = [n for n in ("x", "y", "z") if n not in layout.fields]
    if missing:
        raise ValidationError(f"{where}.fields: no field {missing[0]!r}; a point cloud needs x, "
                              f"y and z, got {sorted(layout.fields)}")
    used = [layout.fields[n] for n in (*_COORDINATES, *_colour_fields(layout.fields))
            if n in layout.fields]
    for field in used:
        if field.count != 1:
            raise ValidationError(f"{field.where(where)}.count: expected 1, got {field.count}")
        if field.name in _COORDINATES and field.datatype not in _FLOATS:
            raise ValidationError(f"{field.where(where)}.datatype: expected FLOAT32 or FLOAT64, "
                                  f"got {field.datatype.name}")
        if field.name in ("rgb", "rgba") and field.datatype not in _PACKED_COLOUR:
            raise ValidationError(f"{field.where(where)}.datatype: packed colour is FLOAT32, "
                                  f"UINT32 or INT32, got {field.datatype.name}")
        if field.name in ("r", "g", "b") and field.datatype is not PointFieldType.UINT8:
            raise ValidationError(f"{field.where(where)}.datatype: expected UINT8, got "
                                  f"{field.datatype.name}")
    for i, a in enumerate(used):
        for b in used[i + 1:]:
            if a.offset < b.offset + b.size and b.offset < a.offset + a.size:
                raise ValidationError(f"{b.where(where)}.offset: bytes {b.offset}–"
                                      f"{b.offset + b.size - 1} overlap field {a.name!r} at "
                                      f"bytes {a.offset}–{a.offset + a.size - 1}")


_COORDINATES = ("x", "y", "z", "normal_x", "normal_y", "normal_z")


def _colour_fields(fields: dict[str, _Field]) -> tuple[str, ...]:
    """The fields colour is read from: packed ``rgb``, else packed ``rgba``, else separate
    ``r``, ``g``, ``b`` (drivers that declare several of them alias the same bytes)."""
    for packed in ("rgb", "rgba"):
        if packed in fields:
            return (packed,)
    return ("r", "g", "b") if all(n in fields for n in ("r", "g", "b")) else ()


def _byte_length(data: Any) -> int:
    return int(data.nbytes) if hasattr(data, "nbytes") else len(data)


def _points(data: Any, layout: _Layout) -> np.ndarray:
    """The points as a structured array of shape (H, W) viewing ``data``'s rows."""
    raw = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) \
        else data.reshape(-1).view(np.uint8)
    dtype = _point_dtype(layout)
    if layout.height * layout.width == 0:
        return np.zeros((layout.height, layout.width), dtype=dtype)
    rows = raw.reshape(layout.height, layout.row_step)[:, :layout.width * layout.point_step]
    return rows.view(dtype)


def _point_dtype(layout: _Layout) -> np.dtype:
    """A structured dtype of ``point_step`` bytes holding the fields Brass reads, in the
    message's byte order; packed colour is seen as its four bytes."""
    names = [n for n in _COORDINATES if n in layout.fields]
    formats: list[Any] = [layout.order + _NUMPY_CODE[layout.fields[n].datatype] for n in names]
    for name in _colour_fields(layout.fields):
        names.append(name)
        formats.append(("u1", 4) if name in ("rgb", "rgba") else "u1")
    return np.dtype({"names": names, "formats": formats,
                     "offsets": [layout.fields[n].offset for n in names],
                     "itemsize": layout.point_step})


def _triple(points: np.ndarray, layout: _Layout, names: tuple[str, str, str]) -> Any:
    """An (H, W, 3) float32 copy of three coordinate fields, or None when absent."""
    if not all(n in layout.fields for n in names):
        return None
    return _filled([points[n] for n in names], np.float32, layout)


def _colour(points: np.ndarray, layout: _Layout) -> Any:
    """(H, W, 3) uint8 RGB from a packed 0x00RRGGBB field or from r, g, b fields."""
    names = _colour_fields(layout.fields)
    if not names:
        return None
    if len(names) == 1:
        packed = points[names[0]]  # (H, W, 4): the bytes of one 0x00RRGGBB word
        # little-endian words store bytes B, G, R, A; big-endian ones A, R, G, B
        columns = [packed[..., i] for i in ((1, 2, 3) if layout.big_endian else (2, 1, 0))]
    else:
        columns = [points[n] for n in names]
    return _filled(columns, np.uint8, layout)


def _filled(columns: list[np.ndarray], dtype: Any, layout: _Layout) -> np.ndarray:
    """A C-contiguous (H, W, k) array (N×k when unorganized) of ``columns``, converted to
    ``dtype`` and native byte order. Column by column: numpy copies a strided column into a
    strided column faster than it gathers a whole strided block."""
    out = np.empty((*columns[0].shape, len(columns)), dtype=dtype)
    for i, column in enumerate(columns):
        out[..., i] = column
    return out.reshape(-1, len(columns)) if layout.height == 1 else out


# ---------------------------------------------------------------- writing


def point_cloud_to_ros(cloud: PointCloud, fmt: RosFormat = RosFormat.CDR, *,
                       stamp_ns: int = 0,
                       rgb_datatype: PointFieldType = PointFieldType.FLOAT32) -> Any:
    """A PointCloud2 message of ``fmt``'s family holding ``cloud`` (xyz, rgb, normals and
    frame; an unorganized cloud has height 1)."""
    if rgb_datatype not in _PACKED_COLOUR:
        raise ValidationError(f"rgb_datatype: packed colour is FLOAT32, UINT32 or INT32, got "
                              f"{rgb_datatype!r}")
    height, width = cloud.shape if cloud.organized else (1, len(cloud))
    layout: list[tuple[str, PointFieldType]] = [("x", PointFieldType.FLOAT32),
                                                ("y", PointFieldType.FLOAT32),
                                                ("z", PointFieldType.FLOAT32)]
    if cloud.rgb is not None:
        layout.append(("rgb", rgb_datatype))
    if cloud.normals is not None:
        layout += [(n, PointFieldType.FLOAT32) for n in ("normal_x", "normal_y", "normal_z")]
    words = _packed_words(cloud, len(layout))
    fields = [build(fmt, "sensor_msgs/msg/PointField", name=name, offset=4 * i,
                    datatype=int(datatype), count=1) for i, (name, datatype) in
              enumerate(layout)]
    return build(fmt, POINTCLOUD2, header=header(fmt, cloud.frame, stamp_ns), height=height,
                 width=width, fields=fields, is_bigendian=False, point_step=4 * len(layout),
                 row_step=4 * len(layout) * width, data=words.view(np.uint8).reshape(-1),
                 is_dense=bool(np.isfinite(cloud.xyz).all()))


def _packed_words(cloud: PointCloud, columns: int) -> np.ndarray:
    """The points as an (N, columns) little-endian float32 block (colour as bytes). Column
    by column: numpy copies one strided column faster than a (N, 3) block into (N, k)."""
    n = len(cloud)
    words = np.empty((n, columns), dtype="<f4")
    _copy_columns(words, 0, cloud.xyz.reshape(n, 3))
    column = 3
    if cloud.rgb is not None:
        colour = cloud.rgb.reshape(n, 3)
        octets = words.view(np.uint8)  # (N, 4 × columns)
        for byte, channel in ((12, 2), (13, 1), (14, 0)):  # B, G, R of 0x00RRGGBB
            octets[:, byte] = colour[:, channel]
        octets[:, 15] = 0
        column = 4
    if cloud.normals is not None:
        _copy_columns(words, column, cloud.normals.reshape(n, 3))
    return words


def _copy_columns(words: np.ndarray, start: int, values: np.ndarray) -> None:
    for i in range(values.shape[1]):
        words[:, start + i] = values[:, i]
