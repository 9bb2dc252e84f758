"""Dataset versions as files on a worker's disk (the ``Materializer`` of contract 4).

``LocalMaterializer`` builds each version once, as a directory tree of hard links to
read-only blobs, and every later call and service instance of the worker (and of the other
workers on the host, which share the cache) reuses it: attaching a warm version is one
``stat``, however many gigabytes it holds. Blobs come from the object store's own files when
it is on this disk, else they are downloaded once into ``<cache>/blobs``. Each blob is
checked against its hash the first time this process links it (and again if its file
changed since), so a corrupt blob is reported, never served.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Protocol

from .blobs import BlobStore, VerifiedFiles, corrupt
from .datasets import DatasetVersion, FileEntry

COMPLETE = ".brass-complete"
USE_REFRESH_S = 3600.0


class Materializer(Protocol):
    def materialize(self, version: DatasetVersion) -> Path: ...


class LocalMaterializer:
    def __init__(self, blobs: BlobStore, cache: str | os.PathLike[str]) -> None:
        self.blobs = blobs
        self.cache = Path(cache)
        self.blob_cache = self.cache / "blobs"
        self.cache.mkdir(parents=True, exist_ok=True)
        self._verified = VerifiedFiles()
        self._touched: dict[Path, float] = {}

    def path_of(self, version: DatasetVersion) -> Path:
        return self.cache / "trees" / version.namespace / version.name / str(version.version)

    def built(self, version: DatasetVersion) -> bool:
        """Whether ``version``'s tree is complete in the cache (one ``stat``)."""
        return (self.path_of(version) / COMPLETE).exists()

    def materialize(self, version: DatasetVersion) -> Path:
        """The root of ``version``'s files, built now if no process of this host has yet."""
        target = self.path_of(version)
        if (target / COMPLETE).exists():
            self._used(target)
            return target / "files"
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=".staging-"))
        # mkdtemp's 0700 would keep the tree from workers running as other users of the
        # group (worker_user.py); the cache folder's own mode decides who else may look.
        os.chmod(staging, 0o755)
        try:
            (staging / "files").mkdir()
            for rel, entry in version.files.items():
                dest = staging / "files" / rel
                dest.parent.mkdir(parents=True, exist_ok=True)
                self._link(entry, f"dataset file {rel!r} of {version}", dest)
            (staging / COMPLETE).touch()
            os.rename(staging, target)
        except OSError:
            if not (target / COMPLETE).exists():
                raise
            # another process of this host finished the same version first
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return target / "files"

    def _used(self, target: Path) -> None:
        """Note that a call attached ``target`` (its marker's mtime, refreshed at most once
        an hour per process, is what ``brass cache prune`` goes by)."""
        now = time.monotonic()
        if now - self._touched.get(target, -USE_REFRESH_S) < USE_REFRESH_S:
            return
        self._touched[target] = now
        try:
            os.utime(target / COMPLETE)
        except OSError:  # pruned meanwhile, or not ours to touch: the next build renews it
            pass

    def _link(self, entry: FileEntry, where: str, dest: Path) -> None:
        source = self._verified_blob(entry.blob, where)
        try:
            os.link(source, dest)
        except OSError:  # another filesystem: a copy is the only way
            shutil.copyfile(source, dest)
            os.chmod(dest, 0o444)

    def _verified_blob(self, digest: str, where: str) -> Path:
        local = self.blobs.local_path(digest)
        if local is not None:
            if not self._verified.holds(local, digest):
                raise corrupt(digest, where)
            return local
        cached = self.blob_cache / digest[:2] / digest
        if cached.exists() and not self._verified.holds(cached, digest):
            cached.unlink()  # our own download went bad: fetch it again
        if not cached.exists():
            cached.parent.mkdir(parents=True, exist_ok=True)
            self.blobs.fetch(digest, cached, where)  # verified on the way in
            os.chmod(cached, 0o444)
            self._verified.remember(digest, cached.stat())
        return cached
