"""Tars of named byte strings, the framing of dataset push and pull batches (the client
in ``_dataset_transfer``, the server in ``brass_registry.dataset_api``).

Both ends build a tar as a list of parts (headers, contents, padding) that is sent one
after the other, and read one in place: members come out as slices of the received
buffer, so a batch of blobs is neither joined nor copied on its way to disk.
"""

from __future__ import annotations

import tarfile
from collections.abc import Iterable, Iterator

Data = bytes | bytearray | memoryview


class TarFormatError(ValueError):
    """A buffer that is not a complete tar of regular files; the message says why."""


class NotAFile(TarFormatError):
    """A well-formed member that is a folder, link or device."""


def tar_parts(members: Iterable[tuple[str, Data]], mode: int = 0o644) -> list[Data]:
    """A USTAR tar of ``(name, content)`` members, as the parts to send in order."""
    parts: list[Data] = []
    for name, data in members:
        info = tarfile.TarInfo(name)
        info.size, info.mode = len(data), mode
        parts += [info.tobuf(tarfile.USTAR_FORMAT), data,
                  bytes(-len(data) % tarfile.BLOCKSIZE)]
    return [*parts, bytes(2 * tarfile.BLOCKSIZE)]


def tar_members(view: memoryview) -> Iterator[tuple[str, memoryview]]:
    """The members of a tar held in memory, as ``(name, slice of view)``; anything but a
    regular file, a truncated member or a missing end raises TarFormatError."""
    offset = 0
    while offset + tarfile.BLOCKSIZE <= len(view):
        block = bytes(view[offset:offset + tarfile.BLOCKSIZE])
        if not block.strip(b"\0"):
            return  # the end-of-archive blocks
        try:
            info = tarfile.TarInfo.frombuf(block, "utf-8", "surrogateescape")
        except tarfile.TarError as exc:
            raise TarFormatError(f"not a tar archive ({exc})") from None
        start = offset + tarfile.BLOCKSIZE
        if not info.isfile():
            raise NotAFile(f"member {info.name!r} is not a file")
        if start + info.size > len(view):
            raise TarFormatError(f"member {info.name!r} is cut short")
        yield info.name, view[start:start + info.size]
        offset = start + -(-info.size // tarfile.BLOCKSIZE) * tarfile.BLOCKSIZE
    raise TarFormatError("the archive ends without its end-of-archive blocks"
                         if offset else "not a tar archive (empty)")
