"""Out-of-band payloads (contract 5 of DESIGN.md): bodies above a threshold travel by
reference, so the broker stream carries control only.

``FilePayloadStore`` keeps payloads as files in a directory both sides can see (``/dev/shm``
when gateway and worker share a host, a shared volume in compose); readers map the file, so
arrays decode without a copy. ``RedisPayloadStore`` is the fallback when they share nothing
but Redis.
"""

from __future__ import annotations

import hashlib
import mmap
import os
import secrets
import time
from pathlib import Path
from typing import Protocol

from . import _keys

INLINE_LIMIT = 64 * 1024
PAYLOAD_TTL_S = 3600
IOV_MAX = 1024


class PayloadStore(Protocol):
    def put(self, data: bytes | memoryview) -> str: ...

    def put_parts(self, parts: list[bytes | memoryview]) -> str: ...

    def get(self, ref: str) -> bytes | mmap.mmap: ...

    def delete(self, ref: str) -> None: ...


class FilePayloadStore:
    """Payloads as files named by random ids in ``directory``."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True, mode=0o700)

    def put(self, data: bytes | memoryview) -> str:
        return self.put_parts([data])

    def put_parts(self, parts: list[bytes | memoryview]) -> str:
        """Store the concatenation of ``parts`` without joining them in memory first."""
        writer = self.create()
        writer.write_parts(parts)
        return writer.finish()

    def create(self) -> PayloadWriter:
        """A payload written piece by piece (a request body as it arrives)."""
        return PayloadWriter(self.directory)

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
                if path.stat().st_mtime < cutoff:
                    path.unlink()
                    removed += 1
            except FileNotFoundError:
                continue
        return removed


class PayloadWriter:
    """A payload file being written; ``finish`` makes it visible under its id."""

    def __init__(self, directory: Path) -> None:
        self.ref = secrets.token_hex(16)
        self.directory = directory
        self.tmp = directory / f".{self.ref}.tmp"
        # Group-readable: workers running as other users of the platform's worker group
        # read it; the folder (0700, or group write-only) keeps everyone else out.
        self.fd = os.open(self.tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o640)
        self.size = 0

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

    def put_parts(self, parts: list[bytes | memoryview]) -> str:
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
