"""Same-host dataset transfer: file descriptors over the gateway's transfer socket.

When ``brass dataset push`` or ``pull`` runs on the machine of the gateway it talks to, the
bytes need not go through HTTP. The client opens the files itself, with its own
permissions, and passes their descriptors over a Unix socket (``SCM_RIGHTS``). The gateway
hashes and stores what it reads from them (push), or copies verified blobs into them
inside the kernel (pull). It never opens a path on the client's behalf, so it reads and
writes only what the client could.

The client first asks for a ticket over HTTP (``POST /v1/datasets/{ns}/{name}/local``),
where the gateway checks access as it does for any push or pull. The answer names the
socket of the gateway process that answered. A client on another machine finds no such
socket, or one whose gateway does not know the ticket, and falls back to HTTP.

The server is ``brass_registry.local_transfer``. Messages are msgpack maps, one per
``SOCK_SEQPACKET`` datagram:

- ``{"ticket": t}`` is answered by ``{"ok": true}``, first on every connection;
- ``{"op": "put"}`` with n descriptors of regular files is answered by
  ``{"blobs": [[digest, size, new], ...]}``: each file is stored as a blob, and ``new`` is
  false when the store held that content already;
- ``{"op": "get", "blobs": [digest, ...]}`` with n descriptors of files opened for
  writing is answered by ``{"sizes": [...]}``: each file receives its blob, verified first;
- ``{"op": "commit"}`` (push) with the descriptor of one file holding the new version's
  msgpack ``{"files": {path: [digest, size]}, "message": str, "public": bool | None}`` is
  answered as ``POST /v1/datasets/{ns}/{name}/versions`` is. The manifest goes in a file
  because one datagram is small, and a push of 10,000 files makes one of a megabyte;
- an error is answered by ``{"error": {...}}`` (``BrassError.to_wire()``), and the
  connection stays usable.
"""

from __future__ import annotations

import os
import socket
import tempfile
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import msgpack

from ._exceptions import BrassError, NotFound, Unauthorized, ValidationError, error_from_wire

MAX_FDS = 128              # descriptors per message (the kernel allows 253)
MAX_MESSAGE = 1 << 20      # bytes of one message's msgpack
TRANSFER_ENV = "BRASS_TRANSFER"  # "auto" (default), "local" or "http"
MODES = ("auto", "local", "http")


class TransferUnavailable(BrassError):
    """``--transfer local`` was asked for, and this gateway cannot be reached that way."""

    status = 503
    code = "transfer_unavailable"


def send(sock: socket.socket, message: dict[str, Any], fds: Sequence[int] = ()) -> None:
    socket.send_fds(sock, [msgpack.packb(message)], list(fds))


def receive(sock: socket.socket) -> tuple[dict[str, Any] | None, list[int]]:
    """The next message and the descriptors that came with it; None when the peer closed
    the connection. A message that is not a msgpack map, or that carried more than
    MAX_FDS descriptors (the kernel closes the rest), raises ValidationError."""
    data, fds, flags, _ = socket.recv_fds(sock, MAX_MESSAGE, MAX_FDS)
    if not data and not fds:
        return None, []
    problem = ""
    if flags & socket.MSG_CTRUNC:
        problem = f"more than {MAX_FDS} file descriptors in one message"
    elif flags & socket.MSG_TRUNC:
        problem = f"a message over {MAX_MESSAGE} bytes"
    else:
        try:
            message = msgpack.unpackb(data)
        except (ValueError, msgpack.ExtraData) as exc:
            problem = f"a message that is not msgpack ({exc})"
        else:
            if isinstance(message, dict):
                return message, fds
            problem = "a message that is not a map"
    close_all(fds)
    raise ValidationError(f"transfer socket: {problem}")


def close_all(fds: Iterable[int]) -> None:
    for fd in fds:
        try:
            os.close(fd)
        except OSError:
            pass


def mode_from_env(mode: str | None) -> str:
    chosen = mode or os.environ.get(TRANSFER_ENV) or "auto"
    if chosen not in MODES:
        raise ValidationError(f"transfer mode {chosen!r} ({TRANSFER_ENV} or --transfer): "
                              f"expected one of {', '.join(MODES)}")
    return chosen


class _Channel:
    """One connection to a transfer socket, its ticket presented."""

    def __init__(self, path: str, ticket: str, timeout_s: float) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self.sock.settimeout(timeout_s)
            self.sock.connect(path)
            self.request({"ticket": ticket})
        except BaseException:
            self.sock.close()
            raise

    def request(self, message: dict[str, Any], fds: Sequence[int] = ()) -> dict[str, Any]:
        send(self.sock, message, fds)
        answer, extra = receive(self.sock)
        close_all(extra)
        if answer is None:
            raise BrassError("transfer socket: the gateway closed the connection")
        if "error" in answer:
            error = answer["error"]
            raise error_from_wire(error, int(error.get("status", 500)))
        return answer

    def close(self) -> None:
        self.sock.close()


class LocalTransfer:
    """A push's or a pull's use of the transfer socket: one connection per thread."""

    def __init__(self, path: str, ticket: str, timeout_s: float) -> None:
        self.path = path
        self.ticket = ticket
        self.timeout_s = timeout_s
        self._local = threading.local()
        self._all: list[_Channel] = []
        self._lock = threading.Lock()
        self._channel()  # the first connection proves the socket and the ticket

    @classmethod
    def offer(cls, ask: Callable[[str, str, Any], Any], gateway: str, timeout_s: float,
              namespace: str, name: str, mode: str, version: int | None = None,
              required: bool = False) -> LocalTransfer | None:
        """A transfer over the socket of the gateway at ``gateway`` (asked through
        ``ask(method, path, json_body)``) if it is on this machine, else None (or
        TransferUnavailable when ``required``)."""
        body: dict[str, Any] = {"mode": mode}
        if version is not None:
            body["version"] = version
        try:
            answer = ask("POST", f"/v1/datasets/{namespace}/{name}/local", body)
            return cls(str(answer["socket"]), str(answer["ticket"]), timeout_s)
        except (OSError, NotFound, Unauthorized, KeyError, TypeError) as exc:
            # No route (an older gateway), no socket here, or the socket of another
            # gateway (the ticket is not its own): HTTP it is.
            if required:
                raise TransferUnavailable(
                    f"the gateway at {gateway} cannot be reached through a transfer "
                    f"socket from this machine ({exc}); use --transfer http") from None
            return None

    def _channel(self) -> _Channel:
        channel: _Channel | None = getattr(self._local, "channel", None)
        if channel is None:
            channel = _Channel(self.path, self.ticket, self.timeout_s)
            self._local.channel = channel
            with self._lock:
                self._all.append(channel)
        return channel

    def put(self, paths: Sequence[str | Path]) -> list[tuple[str, int, bool]]:
        """Store each file as a blob: (digest, size, whether it was new) for each."""
        fds = _open_all(paths, os.O_RDONLY)
        try:
            answer = self._channel().request({"op": "put"}, fds)
        finally:
            close_all(fds)
        return [(str(d), int(s), bool(new)) for d, s, new in answer["blobs"]]

    def get(self, digests: Sequence[str], paths: Sequence[str | Path]) -> list[int]:
        """Write blob ``digests[i]`` to ``paths[i]`` (created or truncated): the sizes
        written. A file is left empty or partial only if an error is raised."""
        fds = _open_all(paths, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        try:
            answer = self._channel().request({"op": "get", "blobs": list(digests)}, fds)
        finally:
            close_all(fds)
        return [int(s) for s in answer["sizes"]]

    def commit(self, version: dict[str, Any]) -> dict[str, Any]:
        """Make the pushed version (``files``, ``message``, ``public``) from blobs stored
        already: the answer of ``POST /v1/datasets/{ns}/{name}/versions``."""
        fd = _memory_file(msgpack.packb(version))
        try:
            return self._channel().request({"op": "commit"}, [fd])
        finally:
            os.close(fd)

    def close(self) -> None:
        with self._lock:
            channels, self._all = self._all, []
        for channel in channels:
            channel.close()


def _memory_file(data: bytes) -> int:
    """A descriptor of an unnamed file holding ``data`` (in memory where the system can)."""
    if hasattr(os, "memfd_create"):
        fd = os.memfd_create("brass-version", os.MFD_CLOEXEC)
    else:  # an unlinked temporary file
        with tempfile.TemporaryFile() as unnamed:
            fd = os.dup(unnamed.fileno())
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    except BaseException:
        os.close(fd)
        raise
    return fd


def _open_all(paths: Sequence[str | Path], flags: int) -> list[int]:
    fds: list[int] = []
    try:
        for path in paths:
            fds.append(os.open(path, flags | os.O_CLOEXEC, 0o644))
    except BaseException:
        close_all(fds)
        raise
    return fds
