"""Content digests: the names of blobs in the object store, made the same way on both
sides of a push and a pull.

A new blob is named ``b3-`` followed by the BLAKE3 hash of its content as 64 hex digits.
BLAKE3 is a 256-bit cryptographic hash like SHA-256. On this project's reference machine
it runs at 6 to 7 GB/s on one core, against 1.7 GB/s for OpenSSL's SHA-256, and a push and
a pull each hash every byte. Blobs stored before BLAKE3 are named by their SHA-256 as
64 hex digits alone. Those names stay valid: ``ContentHash(like=name)`` hashes the way
that ``name`` was made, so an old version, or an older client's upload, is checked just
like a new one.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Any

import blake3

CHUNK = 1 << 20
BLAKE3_PREFIX = "b3-"
DIGEST_RE = re.compile(r"^(b3-)?[0-9a-f]{64}$")
DIGEST_FORMS = "'b3-' and 64 lowercase hex digits (BLAKE3), or 64 hex digits (SHA-256)"

Data = bytes | bytearray | memoryview


def is_digest(name: object) -> bool:
    return isinstance(name, str) and DIGEST_RE.match(name) is not None


def hex_part(name: str) -> str:
    """The 64 hex digits of a digest, whichever hash made it (shards the object store)."""
    return name[-64:]


class ContentHash:
    """A hash being fed content: BLAKE3 for new blobs, or the hash that made ``like``."""

    __slots__ = ("_hash", "_prefix")

    def __init__(self, like: str | None = None) -> None:
        self._hash: Any
        if like is not None and not like.startswith(BLAKE3_PREFIX):
            self._hash, self._prefix = hashlib.sha256(), ""
        else:
            self._hash, self._prefix = blake3.blake3(), BLAKE3_PREFIX

    def update(self, data: Data) -> None:
        self._hash.update(data)

    def name(self) -> str:
        return self._prefix + self._hash.hexdigest()


def content_digest(data: Data, like: str | None = None) -> str:
    hashed = ContentHash(like)
    hashed.update(data)
    return hashed.name()


def file_digest(path: str | Path, like: str | None = None) -> str:
    """The digest of a file's content, read in CHUNK pieces."""
    hashed = ContentHash(like)
    buffer = bytearray(CHUNK)
    view = memoryview(buffer)
    with open(path, "rb", buffering=0) as f:
        while n := f.readinto(buffer):
            hashed.update(view[:n])
    return hashed.name()
