"""Out-of-band payloads (contract 5 of DESIGN.md): bodies above a threshold travel by
reference, so the broker stream carries control only.

``FilePayloadStore`` keeps payloads as files in a directory both sides can see (``/dev/shm``
when gateway and worker share a host, a shared volume in compose); readers map the file, so
arrays decode without a copy. ``RedisPayloadStore`` is the fallback when they share nothing
but Redis.

Files are reused. In memory, writing 4.6 MB into a new file costs 1.4 ms here, most of it
allocating and zeroing pages, where writing over pages a file has already costs 0.45 ms; a
call with a large body and a large reply writes two. So a payload that is done with can be
``keep``-ed: hidden under a new random name, for ``create(reuse=name)`` to write the next
payload into. Who may reuse what is the gateway's choice (``brass_gateway.payload_pool``):
a file only ever serves one service version's calls, whose workers see all of them anyway.
"""

from __future__ import annotations

import contextlib
import hashlib
import mmap
import os
import secrets
import stat
import time
from pathlib import Path
from typing import Protocol

from . import _keys

INLINE_LIMIT = 64 * 1024
PAYLOAD_TTL_S = 3600
IOV_MAX = 1024


class PayloadStore(Protocol):
    def put(self, data: bytes | memoryview) -> str: ...

    def put_parts(self, parts: list[bytes | memoryview], reuse: str | None = None) -> str: ...

    def get(self, ref: str) -> bytes | mmap.mmap: ...

    def delete(self, ref: str) -> None: ...


class FilePayloadStore:
    """Payloads as files named by random ids in ``directory``."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True, mode=0o700)

    def put(self, data: bytes | memoryview) -> str:
        return self.put_parts([data])

    def put_parts(self, parts: list[bytes | memoryview], reuse: str | None = None) -> str:
        """Store the concatenation of ``parts`` without joining them in memory first (into
        the kept file ``reuse`` if it can)."""
        writer = self.create(reuse)
        writer.write_parts(parts)
        return writer.finish()

    def create(self, reuse: str | None = None) -> PayloadWriter:
        """A payload written piece by piece (a request body as it arrives), over the pages
        of the kept file ``reuse`` when it is there and this process may write it."""
        return PayloadWriter(self.directory, reuse)

    def keep(self, ref: str) -> tuple[str, int] | None:
        """Hide the finished payload ``ref`` for reuse: its new name and size, or None if
        it is gone. Whoever reads it must be done with it."""
        path = self._path(ref)
        name = f".kept-{secrets.token_hex(16)}"
        try:
            size = path.stat().st_size
            os.rename(path, self.directory / name)
        except FileNotFoundError:
            return None
        return name, size

    def discard(self, name: str) -> None:
        """Delete a kept file (``keep``'s name)."""
        if not _is_kept_name(name):
            raise KeyError(f"kept payload name {name!r} is not valid")
        with contextlib.suppress(FileNotFoundError):
            (self.directory / name).unlink()

    def holds(self, name: str) -> bool:
        """Whether the kept file ``name`` is still there (not taken by a writer)."""
        return (self.directory / name).exists()

    def _path(self, ref: str) -> Path:
        if not ref.isalnum():
            raise KeyError(f"payload reference {ref!r} is not valid")
        return self.directory / ref

    def get(self, ref: str) -> bytes | mmap.mmap:
        path = self._path(ref)
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size == 0:
                return b""
            return mmap.mmap(f.fileno(), size, access=mmap.ACCESS_READ)

    def delete(self, ref: str) -> None:
        try:
            self._path(ref).unlink()
        except FileNotFoundError:
            pass

    def sweep(self, older_than_s: float = PAYLOAD_TTL_S) -> int:
        """Remove payloads nobody collected (their caller gave up or died)."""
        cutoff = time.time() - older_than_s
        removed = 0
        for path in self.directory.iterdir():
            try:
                info = path.lstat()
                # payloads are regular files; the gateways' reply sockets live here too
                if stat.S_ISREG(info.st_mode) and info.st_mtime < cutoff:
                    path.unlink()
                    removed += 1
            except FileNotFoundError:
                continue
        return removed


def _is_kept_name(name: str) -> bool:
    """A name ``keep`` gives (nothing else may be written over, or removed, by name)."""
    return name.startswith(".kept-") and name[6:].isalnum()


class PayloadWriter:
    """A payload file being written; ``finish`` makes it visible under its id. Written over
    a kept file (``reuse``), it is cut to what was written when finished."""

    def __init__(self, directory: Path, reuse: str | None = None) -> None:
        self.ref = secrets.token_hex(16)
        self.directory = directory
        self.tmp = directory / f".{self.ref}.tmp"
        self.size = 0
        self.reused = False
        if reuse is not None and _is_kept_name(reuse):
            try:
                os.rename(directory / reuse, self.tmp)
            except FileNotFoundError:
                pass  # taken or removed meanwhile: a new file
            else:
                try:
                    self.fd = os.open(self.tmp, os.O_WRONLY)  # not truncated: pages kept
                    self.reused = True
                    return
                except PermissionError:  # another user's: removed, and a new file instead
                    with contextlib.suppress(OSError):
                        self.tmp.unlink()
                    self.ref = secrets.token_hex(16)
                    self.tmp = directory / f".{self.ref}.tmp"
        # Group-readable: workers running as other users of the platform's worker group
        # read it; the folder (0700, or group write-only) keeps everyone else out.
        self.fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o640)

    def write_parts(self, parts: list[bytes | memoryview]) -> None:
        pending = [memoryview(p).cast("B") for p in parts if len(p)]
        while pending:
            written = os.writev(self.fd, pending[:IOV_MAX])
            self.size += written
            while pending and written >= len(pending[0]):
                written -= len(pending[0])
                pending.pop(0)
            if pending and written:
                pending[0] = pending[0][written:]

    def finish(self) -> str:
        if self.reused:
            os.ftruncate(self.fd, self.size)  # nothing of the old content stays
        os.close(self.fd)
        os.replace(self.tmp, self.directory / self.ref)
        return self.ref

    def abort(self) -> None:
        os.close(self.fd)
        self.tmp.unlink(missing_ok=True)


class RedisPayloadStore:
    """Payloads as Redis strings with a TTL (for hosts that share only the broker)."""

    def __init__(self, redis: object) -> None:
        self.redis = redis

    def put(self, data: bytes | memoryview) -> str:
        ref = secrets.token_hex(16)
        self.redis.set(_keys.payload(ref), bytes(data), ex=PAYLOAD_TTL_S)  # type: ignore[attr-defined]
        return ref

    def put_parts(self, parts: list[bytes | memoryview], reuse: str | None = None) -> str:
        return self.put(b"".join(parts))

    def get(self, ref: str) -> bytes:
        data = self.redis.get(_keys.payload(ref))  # type: ignore[attr-defined]
        if data is None:
            raise KeyError(f"payload {ref} is gone (expired or already collected)")
        return bytes(data)

    def delete(self, ref: str) -> None:
        self.redis.delete(_keys.payload(ref))  # type: ignore[attr-defined]


def default_payload_dir(home: Path) -> Path:
    """``/dev/shm`` (memory) when present, else under the Brass home."""
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        tag = hashlib.sha256(str(home.resolve()).encode()).hexdigest()[:12]
        return shm / f"brass-{os.getuid()}-{tag}"
    return home / "payloads"
