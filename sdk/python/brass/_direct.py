"""Replies straight from a worker to the gateway waiting for them (DESIGN.md, "One call, end
to end").

A gateway whose payload folder its workers share listens on a unix socket in a folder of its
own inside it (``.replies``: the workers' group may enter it, not write it, so no worker can
replace the socket with its own) and names it in each request it may take a direct reply
for. The worker writes the reply there
before its finish script goes to Redis, and tells the script to leave the reply stream out:
the call skips a hop through Redis both ways (the script's run and the gateway's read). The
stream stays the way for everything else: requests a client may send again (their replies
must follow the ``done`` marker), redelivered ones, peer calls, and any reply whose socket
cannot be written.

A frame is a 4-byte big-endian length and the msgpack array ``[request id, status, body,
body ref]`` (a large body travels as a payload file named by ``body ref``, as on the
stream).
"""

from __future__ import annotations

import logging
import re
import socket
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack

from ._payloads import INLINE_LIMIT

log = logging.getLogger("brass.direct")
MAX_FRAME = INLINE_LIMIT + 4096  # larger bodies travel as payload files
RETRY_AFTER_S = 5.0              # a socket that failed is not tried again for this long
SEND_TIMEOUT_S = 1.0
FOLDER = ".replies"              # in the payload folder; the gateways' own
STALE_SOCKET_S = 60.0            # a socket nobody listens on is removed once this old
_SOCKET_NAME = re.compile(r"^\.replies/[A-Za-z0-9-]{1,64}\.sock$")


def socket_name(gateway_id: str) -> str:
    """The socket's path relative to the payload folder."""
    name = f"{FOLDER}/{gateway_id}.sock"
    if not _SOCKET_NAME.match(name):
        raise ValueError(f"gateway id {gateway_id!r}: expected letters, digits and '-'")
    return name


def sweep_sockets(payload_dir: Path, older_than_s: float = STALE_SOCKET_S) -> int:
    """Remove the reply sockets nobody listens on any more (a gateway that was killed
    leaves its socket behind), leaving those newer than ``older_than_s``; how many were
    removed. A socket is stale when connecting to it is refused; a gateway's server takes
    the probe as a connection that closes at once."""
    cutoff = time.time() - older_than_s
    removed = 0
    try:
        entries = list((payload_dir / FOLDER).iterdir())
    except FileNotFoundError:
        return 0
    for path in entries:
        try:
            info = path.lstat()
            if not stat.S_ISSOCK(info.st_mode) or info.st_mtime >= cutoff:
                continue
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
                probe.settimeout(SEND_TIMEOUT_S)
                try:
                    probe.connect(str(path))
                except ConnectionRefusedError:
                    path.unlink()
                    removed += 1
        except OSError:  # gone meanwhile, or busy: left for the next sweep
            continue
    return removed


def frame(request_id: str, status: int, body: bytes, body_ref: str) -> bytes:
    packed = msgpack.packb([request_id, status, body, body_ref], use_bin_type=True)
    return len(packed).to_bytes(4, "big") + packed


class FrameReader:
    """Splits a byte stream into decoded frames; a malformed one raises ValueError (after
    the whole frames before it)."""

    def __init__(self) -> None:
        self.buffer = bytearray()

    def feed(self, data: bytes) -> Iterator[tuple[str, int, bytes | None, str | None]]:
        self.buffer += data
        while len(self.buffer) >= 4:
            size = int.from_bytes(self.buffer[:4], "big")
            if size > MAX_FRAME:
                raise ValueError(f"direct reply frame of {size} bytes (limit {MAX_FRAME})")
            if len(self.buffer) < 4 + size:
                return
            packed = bytes(self.buffer[4:4 + size])
            del self.buffer[:4 + size]
            try:
                rid, status, body, ref = msgpack.unpackb(packed, raw=False)
            except (ValueError, TypeError, OverflowError, msgpack.UnpackException) as exc:
                raise ValueError(f"malformed direct reply frame ({exc})") from None
            if not (isinstance(rid, str) and type(status) is int and isinstance(body, bytes)
                    and isinstance(ref, str)):
                raise ValueError("malformed direct reply frame: expected [str, int, bytes, "
                                 "str]")
            yield rid, status, body or None, ref or None


class DirectReplies:
    """A worker's connections to the reply sockets of the gateways it answers."""

    def __init__(self, payload_dir: Path | None) -> None:
        self.payload_dir = payload_dir
        self._sockets: dict[str, socket.socket] = {}
        self._failed: dict[str, float] = {}

    def send(self, name: str, frames: list[bytes]) -> bool:
        """Whether ``frames`` were all written to the socket ``name`` (False: use the
        stream)."""
        connection = self._connection(name)
        if connection is None:
            return False
        try:
            connection.sendall(b"".join(frames))
            return True
        except OSError as exc:  # a partial frame may be out: the connection is done for
            self._fail(name, exc)
            return False

    def _connection(self, name: str) -> socket.socket | None:
        found = self._sockets.get(name)
        if found is not None:
            return found
        if (self.payload_dir is None or not _SOCKET_NAME.match(name)
                or time.monotonic() < self._failed.get(name, 0.0)):
            return None
        connection = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        connection.settimeout(SEND_TIMEOUT_S)
        try:
            connection.connect(str(self.payload_dir / name))
        except OSError as exc:
            connection.close()
            self._fail(name, exc)
            return None
        self._sockets[name] = connection
        return connection

    def _fail(self, name: str, exc: Any) -> None:
        log.info("direct replies to %s failed (%s); replying through the stream", name, exc)
        connection = self._sockets.pop(name, None)
        if connection is not None:
            connection.close()
        self._failed[name] = time.monotonic() + RETRY_AFTER_S

    def close(self) -> None:
        for connection in self._sockets.values():
            connection.close()
        self._sockets.clear()
