"""The object store: content-addressed blobs, each named by the hash of its content
(``brass._digest``: BLAKE3 for new blobs, SHA-256 for those stored before).

A blob is stored once however many datasets, versions and paths hold it. ``BlobStore`` is
the interface every dataset component uses; ``FilesystemBlobStore`` keeps
``<root>/<hex[:2]>/<digest>`` (under the Brass home by default, a shared volume in compose) as
read-only files, so worker caches can hard-link them; ``S3BlobStore`` (``s3_blobs.py``)
keeps the same keys in an S3-compatible bucket. ``blob_store_from_env`` picks one.

Content is checked against its name on the way in (an upload whose bytes do not hash to
the name it was sent under is refused) and on the way out (a corrupt blob is reported and
never served).
"""

from __future__ import annotations

import itertools
import os
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Protocol

from brass._digest import (
    CHUNK,
    DIGEST_FORMS,
    DIGEST_RE,
    ContentHash,
    content_digest,
    file_digest,
    hex_part,
)
from brass._exceptions import InternalError, NotFound, PayloadTooLarge, ValidationError

Data = bytes | bytearray | memoryview
_names = itertools.count()
BLOB_STORE_ENV = "BRASS_BLOB_STORE"        # unset or "file": filesystem; "s3://bucket/prefix"
S3_ENDPOINT_ENV = "BRASS_S3_ENDPOINT_URL"  # e.g. a MinIO, Ceph or moto server


@dataclass(frozen=True)
class Blob:
    digest: str  # the content's digest (brass._digest)
    size: int


def check_digest(digest: str) -> str:
    if not isinstance(digest, str) or not DIGEST_RE.match(digest):
        raise ValidationError(f"blob id {digest!r}: expected a content digest, {DIGEST_FORMS}")
    return digest


def corrupt(digest: str, where: str) -> InternalError:
    return InternalError(f"{where}: blob {digest[:12]} is corrupt (its content no longer "
                         "matches its hash); not served. Push the file again to repair it.")


def missing_blob(digest: str, where: str) -> NotFound:
    return NotFound(f"{where}: blob {digest[:12]} is missing from the object store")


class BlobWriter(Protocol):
    """An upload in progress: bytes are hashed as they arrive."""

    def write(self, data: Data) -> None: ...

    def digest(self) -> str:
        """The digest of what was written so far."""
        ...

    def commit(self, digest: str | None = None) -> Blob:
        """Store the bytes as ``digest``; ValidationError (nothing stored) if they hash to
        something else. ``None`` trusts the content (it was made here, not sent)."""
        ...

    def abort(self) -> None: ...


class BlobStore(Protocol):
    def sizes(self, digests: Iterable[str]) -> dict[str, int]:
        """Sizes of the given blobs that are stored; absent ones are left out."""
        ...

    def put_file(self, path: Path) -> Blob: ...

    def writer(self, like: str | None = None) -> BlobWriter:
        """An upload, hashed as it arrives the way ``like`` was made (default: BLAKE3)."""
        ...

    def read(self, digest: str, where: str) -> bytes:
        """The whole content, verified."""
        ...

    def fetch(self, digest: str, dest: Path, where: str) -> Blob:
        """A verified copy of the blob at ``dest`` (atomically: complete or absent)."""
        ...

    def local_path(self, digest: str) -> Path | None:
        """The blob as a local file that may be hard-linked, if this store has one."""
        ...

    def verify(self, digest: str, where: str) -> None: ...

    def describe(self) -> str: ...


def missing(store: BlobStore, digests: Iterable[str]) -> list[str]:
    """Which of ``digests`` the store lacks, in the order given, each once."""
    wanted = list(dict.fromkeys(check_digest(d) for d in digests))
    present = store.sizes(wanted)
    return [d for d in wanted if d not in present]


def put_bytes(store: BlobStore, data: bytes) -> Blob:
    writer = store.writer()
    writer.write(data)
    return writer.commit(content_digest(data))


def put_chunks(store: BlobStore, digest: str, chunks: Iterable[Data]) -> Blob:
    writer = store.writer(check_digest(digest))
    try:
        for chunk in chunks:
            writer.write(chunk)
    except BaseException:
        writer.abort()
        raise
    return writer.commit(digest)


class Readable(Protocol):
    def readinto(self, buffer: memoryview) -> int | None: ...


def copy_hashing(source: Readable, target: BinaryIO, like: str | None = None) -> tuple[str, int]:
    """Copy ``source`` to ``target`` in one pass, hashing on the way: (digest, size); the
    digest is made the way ``like`` was (default: BLAKE3)."""
    digest, size = ContentHash(like), 0
    view = memoryview(bytearray(CHUNK))
    while n := source.readinto(view):
        digest.update(view[:n])
        target.write(view[:n])
        size += n
    return digest.name(), size


class _FileWriter:
    def __init__(self, store: FilesystemBlobStore, like: str | None = None) -> None:
        self.store = store
        # A string, not a Path: an upload of 10,000 small files makes 10,000 of these.
        self.path = f"{store.tmp}/upload-{os.getpid()}-{threading.get_ident()}-{next(_names)}"
        # Created read-only (this descriptor may still write): no chmod before adopting.
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
        try:
            self.fd = os.open(self.path, flags, 0o444)
        except FileNotFoundError:  # someone removed the folder under us: make it again
            os.makedirs(os.path.dirname(self.path), exist_ok=True)
            self.fd = os.open(self.path, flags, 0o444)
        self.hash = ContentHash(like)
        self.size = 0

    def write(self, data: Data) -> None:
        self.hash.update(data)
        view = memoryview(data)
        while view:
            view = view[os.write(self.fd, view):]
        self.size += len(data)

    def digest(self) -> str:
        return self.hash.name()

    def commit(self, digest: str | None = None) -> Blob:
        os.close(self.fd)
        actual = self.hash.name()
        digest = actual if digest is None else digest
        if actual != check_digest(digest):
            _unlink(self.path)
            raise ValidationError(f"blob {digest[:12]}: the content sent hashes to "
                                  f"{actual[:12]} (corrupted in transit, or sent under the "
                                  "wrong name); nothing was stored")
        self.store.adopt(self.path, digest)
        return Blob(digest, self.size)

    def abort(self) -> None:
        os.close(self.fd)
        _unlink(self.path)


def _unlink(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def fetch_verified(source: Any, digest: str, dest: Path, where: str) -> Blob:
    """Copy ``source`` (anything with ``readinto``) to ``dest``, which appears only once its
    content has hashed to ``digest``; a corrupt blob is reported and never lands."""
    fd, name = tempfile.mkstemp(dir=dest.parent, prefix=".fetch-")
    try:
        with os.fdopen(fd, "wb") as out:
            actual, size = copy_hashing(source, out, digest)
        if actual != digest:
            raise corrupt(digest, where)
        os.replace(name, dest)
    except BaseException:
        Path(name).unlink(missing_ok=True)
        raise
    return Blob(digest, size)


Signature = tuple[int, int, int, int]


def signature(st: os.stat_result) -> Signature:
    """What changes when a file's content may have: inode, size, mtime and ctime (a write
    moves mtime, a chmod or a rename ctime)."""
    return (st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


class VerifiedFiles:
    """Local files known to hold their digest: each is hashed once and trusted again while
    its signature is unchanged, so rereading a verified blob costs a ``stat``, not a hash.
    The most recent ``limit`` files are remembered."""

    def __init__(self, limit: int = 200_000) -> None:
        self.limit = limit
        self._known: OrderedDict[str, Signature] = OrderedDict()
        self._lock = threading.Lock()

    def remember(self, digest: str, st: os.stat_result) -> None:
        with self._lock:
            self._known[digest] = signature(st)
            self._known.move_to_end(digest)
            while len(self._known) > self.limit:
                self._known.popitem(last=False)

    def known(self, digest: str, st: os.stat_result) -> bool:
        """Whether the file ``st`` describes was verified as ``digest`` and is unchanged."""
        with self._lock:
            return self._known.get(digest) == signature(st)

    def holds(self, path: Path, digest: str) -> bool:
        """Whether ``path`` holds ``digest``: hashed unless known and unchanged."""
        st = path.stat()
        if self.known(digest, st):
            return True
        if file_digest(path, digest) != digest:
            return False
        self.remember(digest, st)
        return True


class FilesystemBlobStore:
    """Blobs as read-only files under one directory. Blobs this process stored or has read
    and checked are not hashed again on later reads while their files are unchanged."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self._tmp = self.root / ".tmp"
        self._tmp_made = False
        self.verified = VerifiedFiles()

    @property
    def tmp(self) -> Path:
        """Where uploads are written before they are verified (made on first use, so that
        a process that only reads, such as a gateway, leaves no folders behind)."""
        if not self._tmp_made:
            self._tmp.mkdir(parents=True, exist_ok=True)
            self._tmp_made = True
        return self._tmp

    def describe(self) -> str:
        return f"filesystem {self.root}"

    def path(self, digest: str) -> Path:
        check_digest(digest)
        return self.root / hex_part(digest)[:2] / digest

    def sizes(self, digests: Iterable[str]) -> dict[str, int]:
        root, out = str(self.root), {}
        for digest in digests:
            check_digest(digest)
            try:  # os.stat on a string: this runs for every file of every push
                out[digest] = os.stat(f"{root}/{hex_part(digest)[:2]}/{digest}").st_size
            except FileNotFoundError:
                continue
        return out

    def adopt(self, tmp: str | Path, digest: str) -> None:
        """Move a complete, verified, read-only file into place as ``digest``. If that content is
        stored already, the same bytes replace it: no check first, which saves a ``stat``
        per blob on every upload."""
        shard = f"{self.root}/{hex_part(check_digest(digest))[:2]}"
        target = f"{shard}/{digest}"
        try:
            os.replace(tmp, target)
        except FileNotFoundError:  # the first blob of its shard
            os.makedirs(shard, exist_ok=True)
            os.replace(tmp, target)
        self.verified.remember(digest, os.stat(target))

    def store_descriptor(self, fd: int, limit: int, buffer: bytearray) -> tuple[str, int, bool]:
        """Store what can be read from ``fd`` (from its start, through ``buffer``), hashed
        as it is copied: (digest, size, whether it was new). The hot loop of a same-host
        push (``local_transfer``), one call per file: string paths, and a hard link that
        fails when the content is stored already instead of a stat before a rename."""
        tmp = f"{self.tmp}/fd-{os.getpid()}-{next(_names)}"
        out = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o444)
        hashed, view, size = ContentHash(), memoryview(buffer), 0
        try:
            try:
                while n := os.preadv(fd, [buffer], size):
                    size += n
                    if size > limit:
                        raise PayloadTooLarge(f"push: a file grew past the blob limit of "
                                              f"{limit} bytes while it was read")
                    hashed.update(view[:n])
                    data = view[:n]
                    while data:
                        data = data[os.write(out, data):]
            finally:
                os.close(out)
            digest = hashed.name()
            shard = f"{self.root}/{hex_part(digest)[:2]}"
            try:
                os.link(tmp, f"{shard}/{digest}")
            except FileNotFoundError:  # the first blob of its shard
                os.makedirs(shard, exist_ok=True)
                os.link(tmp, f"{shard}/{digest}")
            except FileExistsError:
                if os.stat(f"{shard}/{digest}").st_size == size:
                    return digest, size, False
                os.replace(tmp, f"{shard}/{digest}")  # the wrong size: a corrupt blob, repaired
                return digest, size, True
            return digest, size, True
        finally:
            _unlink(tmp)

    def put_file(self, path: Path) -> Blob:
        """Store a file's content (read once: hashed while it is copied)."""
        try:
            fd, name = tempfile.mkstemp(dir=self.tmp, prefix="put-")
        except FileNotFoundError:  # someone removed the folder under us: make it again
            self._tmp.mkdir(parents=True, exist_ok=True)
            fd, name = tempfile.mkstemp(dir=self.tmp, prefix="put-")
        try:
            with os.fdopen(fd, "wb") as out, open(path, "rb") as source:
                digest, size = copy_hashing(source, out)
            os.chmod(name, 0o444)
            self.adopt(Path(name), digest)
        except BaseException:
            Path(name).unlink(missing_ok=True)
            raise
        return Blob(digest, size)

    def writer(self, like: str | None = None) -> BlobWriter:
        return _FileWriter(self, like)

    def local_path(self, digest: str) -> Path | None:
        path = self.path(digest)
        return path if path.exists() else None

    def _existing(self, digest: str, where: str) -> Path:
        path = self.path(digest)
        if not path.exists():
            raise missing_blob(digest, where)
        return path

    def verify(self, digest: str, where: str) -> None:
        path = self._existing(digest, where)
        if file_digest(path, digest) != digest:
            raise corrupt(digest, where)
        self.verified.remember(digest, path.stat())

    def read(self, digest: str, where: str) -> bytes:
        try:
            with open(self.path(digest), "rb") as f:
                st = os.fstat(f.fileno())
                data = f.read()
        except FileNotFoundError:
            raise missing_blob(digest, where) from None
        if not self.verified.known(digest, st):
            if content_digest(data, digest) != digest:
                raise corrupt(digest, where)
            self.verified.remember(digest, st)
        return data

    def fetch(self, digest: str, dest: Path, where: str) -> Blob:
        with open(self._existing(digest, where), "rb") as src:
            return fetch_verified(src, digest, dest, where)

    def digests(self) -> Iterator[str]:
        """Every stored blob (for maintenance and tests)."""
        for shard in sorted(self.root.glob("[0-9a-f][0-9a-f]")):
            yield from sorted(p.name for p in shard.iterdir() if DIGEST_RE.match(p.name))


def blob_store_from_env(datasets_root: Path) -> BlobStore:
    """The object store this installation is configured for: ``BRASS_BLOB_STORE`` unset (or
    ``file``) keeps blobs under ``<datasets_root>/blobs``; ``s3://bucket/prefix`` keeps them
    in that bucket (``BRASS_S3_ENDPOINT_URL`` for a non-AWS endpoint, credentials the usual
    AWS way)."""
    spec = os.environ.get(BLOB_STORE_ENV, "").strip()
    if spec in ("", "file"):
        return FilesystemBlobStore(datasets_root / "blobs")
    if spec.startswith("s3://"):
        from .s3_blobs import S3BlobStore

        bucket, _, prefix = spec[len("s3://"):].partition("/")
        return S3BlobStore(bucket, prefix, endpoint_url=os.environ.get(S3_ENDPOINT_ENV))
    raise ValidationError(f"{BLOB_STORE_ENV}={spec!r}: expected 'file' or "
                          "'s3://bucket[/prefix]'")
