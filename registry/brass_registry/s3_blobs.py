"""Blobs in an S3-compatible bucket, for installations that outgrow one disk.

Keys are ``<prefix>blobs/<sha[:2]>/<sha>``, the filesystem store's layout. Uploads are
verified before they are written (S3 PUTs are atomic, so a blob is complete or absent) and
downloads after they are read. Needs ``boto3`` (the ``s3`` extra of ``brass-registry``).
Tested against moto's S3 server mode on 127.0.0.1, the only S3 endpoint that runs on the
development machines; MinIO, Ceph and AWS speak the same API.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from brass._digest import ContentHash, content_digest, file_digest
from brass._exceptions import BrassError, ValidationError

from .blobs import (
    CHUNK,
    Blob,
    BlobWriter,
    Data,
    check_digest,
    corrupt,
    fetch_verified,
    missing_blob,
)

LOOKUP_THREADS = 16
SPOOL_BYTES = 64 * 1024 * 1024


def _boto3() -> Any:
    try:
        import boto3
    except ImportError:
        raise BrassError("the S3 object store needs boto3: pip install "
                         "'brass-registry[s3]'") from None
    return boto3


def _is_absent(exc: Exception) -> bool:
    code = str(getattr(exc, "response", {}).get("Error", {}).get("Code", ""))
    return code in ("404", "NoSuchKey", "NotFound")


class _S3Writer:
    def __init__(self, store: S3BlobStore, like: str | None = None) -> None:
        self.store = store
        self.file = tempfile.SpooledTemporaryFile(max_size=SPOOL_BYTES)  # noqa: SIM115
        self.hash = ContentHash(like)
        self.size = 0

    def write(self, data: Data) -> None:
        self.hash.update(data)
        self.file.write(data)
        self.size += len(data)

    def digest(self) -> str:
        return self.hash.name()

    def commit(self, digest: str | None = None) -> Blob:
        actual = self.hash.name()
        digest = actual if digest is None else digest
        if actual != check_digest(digest):
            self.abort()
            raise ValidationError(f"blob {digest[:12]}: the content sent hashes to "
                                  f"{actual[:12]} (corrupted in transit, or sent under the "
                                  "wrong name); nothing was stored")
        with self.file:
            if digest not in self.store.sizes([digest]):
                self.file.seek(0)
                self.store.client.upload_fileobj(self.file, self.store.bucket,
                                                 self.store.key(digest))
        return Blob(digest, self.size)

    def abort(self) -> None:
        self.file.close()


class S3BlobStore:
    def __init__(self, bucket: str, prefix: str = "", client: Any = None,
                 endpoint_url: str | None = None) -> None:
        if not bucket:
            raise ValidationError("S3 object store: no bucket given (s3://bucket[/prefix])")
        self.bucket = bucket
        self.prefix = prefix.strip("/") + "/" if prefix.strip("/") else ""
        self.client = client or _boto3().client("s3", endpoint_url=endpoint_url)

    def describe(self) -> str:
        return f"s3://{self.bucket}/{self.prefix}"

    def key(self, digest: str) -> str:
        check_digest(digest)
        return f"{self.prefix}blobs/{digest[:2]}/{digest}"

    def _size(self, digest: str) -> int | None:
        try:
            head = self.client.head_object(Bucket=self.bucket, Key=self.key(digest))
        except Exception as exc:
            if _is_absent(exc):
                return None
            raise
        return int(head["ContentLength"])

    def sizes(self, digests: Iterable[str]) -> dict[str, int]:
        wanted = list(digests)
        if len(wanted) <= 1:
            found = [self._size(d) for d in wanted]
        else:
            with ThreadPoolExecutor(LOOKUP_THREADS) as pool:
                found = list(pool.map(self._size, wanted))
        return {d: s for d, s in zip(wanted, found) if s is not None}

    def put_file(self, path: Path) -> Blob:
        digest = file_digest(path)
        size = os.path.getsize(path)
        if digest not in self.sizes([digest]):
            self.client.upload_file(str(path), self.bucket, self.key(digest))
        return Blob(digest, size)

    def writer(self, like: str | None = None) -> BlobWriter:
        return _S3Writer(self, like)

    def local_path(self, digest: str) -> Path | None:
        return None

    def _body(self, digest: str, where: str) -> Any:
        try:
            return self.client.get_object(Bucket=self.bucket, Key=self.key(digest))["Body"]
        except Exception as exc:
            if _is_absent(exc):
                raise missing_blob(digest, where) from None
            raise

    def read(self, digest: str, where: str) -> bytes:
        data = bytes(self._body(digest, where).read())
        if content_digest(data, digest) != digest:
            raise corrupt(digest, where)
        return data

    def verify(self, digest: str, where: str) -> None:
        body, hashed = self._body(digest, where), ContentHash(digest)
        while chunk := body.read(CHUNK):
            hashed.update(chunk)
        if hashed.name() != digest:
            raise corrupt(digest, where)

    def fetch(self, digest: str, dest: Path, where: str) -> Blob:
        return fetch_verified(_Readable(self._body(digest, where)), digest, dest, where)


class _Readable:
    """``readinto`` over a botocore streaming body, for ``copy_hashing``."""

    def __init__(self, body: Any) -> None:
        self.body = body

    def readinto(self, view: memoryview) -> int:
        chunk = self.body.read(len(view))
        view[:len(chunk)] = chunk
        return len(chunk)
