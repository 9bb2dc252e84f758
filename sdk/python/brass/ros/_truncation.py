"""Which field a short buffer cuts off: walks a message definition over serialised bytes so
that a truncated message is reported as "field 'data' needs 9830400 bytes at byte 68, 4000
remain" rather than as a failed unpack. Runs only after deserialisation has failed.

CDR (ROS 2) aligns each primitive to its size (at most 8) from the start of the payload,
after the 4-byte encapsulation header; strings and sequences start with a uint32 length
(strings count their terminating NUL). ROS 1 serialisation is the same without alignment
or NUL.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rosbags.interfaces import Nodetype

_SIZES = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
          "int32": 4, "uint32": 4, "float32": 4, "int64": 8, "uint64": 8, "float64": 8}


@dataclass(frozen=True)
class Truncation:
    """Field ``path`` needs ``size`` bytes at byte ``position``; ``remaining`` are left."""

    path: str
    position: int
    size: int
    remaining: int

    def describe(self) -> str:
        return (f"field {self.path!r} needs {self.size} byte(s) at byte {self.position}, "
                f"but {max(self.remaining, 0)} remain")


class _Cut(Exception):
    def __init__(self, truncation: Truncation) -> None:
        self.truncation = truncation


class _Walker:
    def __init__(self, fielddefs: Any, payload: memoryview, cdr: bool, little: bool) -> None:
        self.fielddefs, self.payload, self.cdr = fielddefs, payload, cdr
        self.order: Any = "little" if little else "big"
        self.position = 0

    def message(self, type_name: str, path: str) -> None:
        for name, (kind, detail) in self.fielddefs[type_name][1]:
            self.field(kind, detail, f"{path}.{name}" if path else name)

    def field(self, kind: Any, detail: Any, path: str) -> None:
        if kind == Nodetype.NAME:
            self.message(detail, path)
        elif kind == Nodetype.BASE:
            self.string(path) if detail[0] == "string" else self.take(_SIZES[detail[0]], path)
        elif kind == Nodetype.ARRAY:
            self.items(detail[0], int(detail[1]), path)
        elif kind == Nodetype.SEQUENCE:
            self.items(detail[0], self.length(f"{path} (length)"), path)

    def items(self, element: Any, count: int, path: str) -> None:
        kind, detail = element
        if kind == Nodetype.BASE and detail[0] != "string":
            size = _SIZES[detail[0]]
            self.take(size * count, path, align=size)
            return
        for index in range(count):
            self.field(kind, detail, f"{path}[{index}]")

    def string(self, path: str) -> None:
        self.take(self.length(f"{path} (length)"), path, align=1)

    def length(self, path: str) -> int:
        start = self.take(4, path)
        return int.from_bytes(self.payload[start:start + 4], self.order)

    def take(self, size: int, path: str, align: int | None = None) -> int:
        alignment = min(align or size, 8) if self.cdr else 1
        self.position += -self.position % alignment
        remaining = len(self.payload) - self.position
        if size > remaining:
            raise _Cut(Truncation(path, self.position + (4 if self.cdr else 0), size,
                                  remaining))
        start = self.position
        self.position += size
        return start


def find_truncation(raw: memoryview, type_name: str, fielddefs: Any,
                    cdr: bool) -> Truncation | None:
    """Where ``raw`` runs out before ``type_name``'s fields do, or None when it does not."""
    if cdr and len(raw) < 4:
        return Truncation("(CDR encapsulation header)", 0, 4, len(raw))
    payload = raw[4:] if cdr else raw
    walker = _Walker(fielddefs, payload, cdr, little=not cdr or raw[1] == 1)
    try:
        walker.message(type_name, "")
    except _Cut as cut:
        return cut.truncation
    return None
