"""ROS messages as bytes: the two serialisation formats, their type stores, message type
names, headers, and the ``{"ros": {...}}`` form in which a message travels in a Brass body.

ROS 2 serialises with CDR (what DDS sends, what rosbag2 stores and what
``rclpy.serialization.serialize_message`` returns: a 4-byte encapsulation header, then the
fields); ROS 1 with its own format (what TCPROS sends and rosbag1 stores). ``rosbags``
(de)serialises both in pure Python from the message definitions it bundles: ROS 2 Humble's
and ROS 1 Noetic's, which for every message Brass converts are the same as in the other
distributions of each family.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from functools import lru_cache
from typing import Any

import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from .._arrays import describe
from .._exceptions import BadRequest, ValidationError
from ._truncation import find_truncation

NS_PER_S = 1_000_000_000


class RosFormat(str, Enum):
    """How a message is serialised: ``cdr`` (ROS 2) or ``ros1`` (ROS 1)."""

    CDR = "cdr"
    ROS1 = "ros1"

    @classmethod
    def parse(cls, text: Any, where: str) -> RosFormat:
        aliases = {"cdr": cls.CDR, "ros2": cls.CDR, "ros1": cls.ROS1}
        if not isinstance(text, str) or text.lower() not in aliases:
            raise BadRequest(f"{where}: ROS format {text!r} is unknown; expected 'cdr' (ROS 2) "
                             "or 'ros1' (ROS 1)")
        return aliases[text.lower()]


_STORES = {RosFormat.CDR: Stores.ROS2_HUMBLE, RosFormat.ROS1: Stores.ROS1_NOETIC}


@lru_cache(maxsize=2)
def typestore(fmt: RosFormat) -> Typestore:
    """The message definitions of ``fmt``'s ROS family."""
    return get_typestore(_STORES[fmt])


def normalize_type(name: Any, where: str) -> str:
    """``sensor_msgs/PointCloud2`` (ROS 1 spelling) or ``sensor_msgs/msg/PointCloud2``
    (ROS 2 spelling) as the ROS 2 spelling, which both type stores use."""
    if not isinstance(name, str):
        raise BadRequest(f"{where}: a ROS message type must be a string such as "
                         f"'sensor_msgs/msg/PointCloud2', got {describe(name)}")
    parts = name.strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and parts[1] == "msg" and parts[0] and parts[2]:
        return "/".join(parts)
    raise BadRequest(f"{where}: {name!r} is not a ROS message type; expected "
                     "'package/msg/Name' or 'package/Name'")


def message_class(fmt: RosFormat, type_name: str) -> Any:
    """The class that holds ``type_name`` messages of ``fmt``'s family."""
    return typestore(fmt).types[type_name]


def build(fmt: RosFormat, type_name: str, **fields: Any) -> Any:
    """A ``type_name`` message of ``fmt``'s family from its fields."""
    return message_class(fmt, type_name)(**fields)


def header(fmt: RosFormat, frame: str, stamp_ns: int = 0) -> Any:
    """A ``std_msgs/Header`` (ROS 1's has a sequence number, left at 0)."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    time = build(fmt, "builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
    if fmt is RosFormat.ROS1:
        return build(fmt, "std_msgs/msg/Header", seq=0, stamp=time, frame_id=frame)
    return build(fmt, "std_msgs/msg/Header", stamp=time, frame_id=frame)


def stamp_of(message: Any) -> int | None:
    """The header stamp of ``message`` in nanoseconds, or None when it has no header."""
    head = getattr(message, "header", None)
    stamp = getattr(head, "stamp", None)
    if stamp is None:
        return None
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def type_name_of(message: Any) -> str:
    """``message``'s type in the ROS 2 spelling (rosbags' ``__msgtype__``, or the module
    path of an rclpy message class)."""
    name = getattr(message, "__msgtype__", None)
    if isinstance(name, str):
        return name
    module = type(message).__module__.split(".")  # rclpy: sensor_msgs.msg._point_cloud2
    if len(module) >= 2 and module[1] == "msg":
        return f"{module[0]}/msg/{type(message).__name__}"
    raise ValidationError(f"{type(message).__name__} is not a ROS message")


def deserialize(data: Any, type_name: str, fmt: RosFormat, where: str) -> Any:
    """The message in ``data``; a truncated or malformed buffer is a ``BadRequest`` naming
    ``where``, the type and, when it is short, the field it cuts off."""
    type_name = normalize_type(type_name, where)
    store = typestore(fmt)
    if type_name not in store.types:
        raise ValidationError(f"{where}: message type {type_name!r} is not known to the "
                              f"{fmt.value} type store")
    raw = _buffer(data, where)
    try:
        if fmt is RosFormat.CDR:
            return store.deserialize_cdr(raw, type_name)
        return store.deserialize_ros1(raw, type_name)
    except (SerdeError, ValueError, IndexError) as exc:
        cut = find_truncation(raw, type_name, store.fielddefs, fmt is RosFormat.CDR)
        detail = f"truncated: {cut.describe()}" if cut else f"malformed: {exc}"
        raise BadRequest(f"{where}: {len(raw)} bytes are not a whole {fmt.value} "
                         f"{type_name} message ({detail})") from None


def serialize(message: Any, fmt: RosFormat) -> bytes:
    """``message``'s bytes in ``fmt`` (little-endian CDR for ROS 2)."""
    type_name = type_name_of(message)
    store = typestore(fmt)
    if fmt is RosFormat.CDR:
        return bytes(store.serialize_cdr(message, type_name, little_endian=True))
    return bytes(store.serialize_ros1(message, type_name))


def _buffer(data: Any, where: str) -> memoryview:
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8 or data.ndim != 1:
            raise ValidationError(f"{where}: message data must be bytes or a 1-D uint8 array, "
                                  f"got {describe(data)}")
        return memoryview(np.ascontiguousarray(data))  # type: ignore[arg-type]
    if isinstance(data, (bytes, bytearray, memoryview)):
        return memoryview(data).cast("B")
    raise ValidationError(f"{where}: message data must be bytes, got {describe(data)}")


@dataclass(frozen=True)
class RosMessage:
    """One serialised message: its ``type`` (ROS 2 spelling), ``format`` and ``data``.

    In a Brass body it is ``{"ros": {"type": ..., "format": "cdr"|"ros1", "data": ...}}``
    where ``data`` is bytes (msgpack bin; ``{"base64": ...}`` in JSON) or a 1-D uint8 array.
    """

    type: str
    format: RosFormat
    data: Any

    @staticmethod
    def is_wire(tree: Any) -> bool:
        return isinstance(tree, dict) and "ros" in tree

    @classmethod
    def from_wire(cls, tree: Any, where: str) -> RosMessage:
        inner = tree.get("ros") if isinstance(tree, dict) else None
        if not isinstance(inner, dict) or len(tree) != 1:
            raise BadRequest(f"{where}: a ROS value is {{\"ros\": {{\"type\", \"format\", "
                             f"\"data\"}}}}, got {describe(tree)}")
        missing = {"type", "format", "data"} - inner.keys()
        unknown = inner.keys() - {"type", "format", "data"}
        if missing or unknown:
            raise BadRequest(f"{where}: a ROS value has keys 'type', 'format' and 'data'; "
                             f"missing {sorted(missing)}, unknown {sorted(unknown)}")
        data = inner["data"]
        if isinstance(data, dict) and set(data) == {"base64"}:
            from .._types import Bytes

            data = Bytes.validate(data, f"{where}.data")
        return cls(normalize_type(inner["type"], f"{where}.type"),
                   RosFormat.parse(inner["format"], f"{where}.format"), data)

    def to_wire(self) -> dict[str, Any]:
        """The ``{"ros": ...}`` tree; a uint8 array stays an array (out of band in msgpack,
        not copied into the head)."""
        data = self.data if isinstance(self.data, (bytes, np.ndarray)) else bytes(self.data)
        return {"ros": {"type": self.type, "format": self.format.value, "data": data}}

    def decode(self, where: str) -> Any:
        """The message object (see ``deserialize``)."""
        return deserialize(self.data, self.type, self.format, where)

    @classmethod
    def encode(cls, message: Any, fmt: RosFormat) -> RosMessage:
        return cls(type_name_of(message), fmt, serialize(message, fmt))

