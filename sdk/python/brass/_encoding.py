"""The media types Brass speaks, apart from the codecs (``_codec``), so that what only needs
their names (the dataset commands, the bulk connection) does not import numpy."""

from __future__ import annotations

from enum import Enum

from ._exceptions import BadRequest


class Encoding(str, Enum):
    """The media types Brass speaks."""

    BINARY = "application/x-brass-msgpack"
    VERBOSE = "application/json"

    @classmethod
    def from_name(cls, name: str) -> Encoding:
        aliases = {"binary": cls.BINARY, "msgpack": cls.BINARY, "verbose": cls.VERBOSE,
                   "json": cls.VERBOSE}
        if name in aliases:
            return aliases[name]
        try:
            return cls(name)
        except ValueError:
            raise BadRequest(f"encoding {name!r}: expected 'binary' or 'verbose'") from None

    @classmethod
    def from_content_type(cls, content_type: str | None) -> Encoding:
        media = (content_type or cls.VERBOSE.value).split(";")[0].strip().lower()
        if media in ("application/x-brass-msgpack", "application/msgpack",
                     "application/x-msgpack"):
            return cls.BINARY
        if media in ("application/json", ""):
            return cls.VERBOSE
        raise BadRequest(f"content type {content_type!r}: expected "
                         f"{cls.BINARY.value} or {cls.VERBOSE.value}")
