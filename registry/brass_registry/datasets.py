"""Datasets: versioned trees of files in a content-addressed store (contract 4 of DESIGN.md).

``DatasetStore`` (versions and blobs) and ``Materializer`` (files on a worker's disk) are the
interfaces every runtime goes through. ``FilesystemDatasetStore`` keeps blobs under
``blobs/<sha256[:2]>/<sha256>`` and each version as an immutable JSON manifest (path ->
blob, size); the head moves by compare-and-swap under a file lock, and change-sets are
rebased onto the head: appends merge, a whole-file write to a path someone else changed
since the base fails with 409.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from brass._exceptions import Conflict, InternalError, NotFound, ValidationError
from brass._references import LATEST, DatasetRef
from brass._resources import Change, ChangeKind, clean_path

CHUNK = 1 << 20


@dataclass(frozen=True)
class FileEntry:
    blob: str  # sha256 hex of the content
    size: int


@dataclass(frozen=True)
class DatasetVersion:
    namespace: str
    name: str
    version: int
    files: dict[str, FileEntry] = field(default_factory=dict)
    parent: int | None = None
    created: float = 0.0
    message: str = ""

    @property
    def qualified_name(self) -> str:
        return f"{self.namespace}/{self.name}"

    def __str__(self) -> str:
        return f"{self.qualified_name}@{self.version}"


class DatasetStore(Protocol):
    def resolve(self, ref: DatasetRef) -> DatasetVersion: ...

    def versions(self, qualified_name: str) -> list[int]: ...

    def list_datasets(self) -> list[str]: ...

    def blob_path(self, digest: str) -> Path: ...

    def put_file(self, path: Path) -> FileEntry: ...

    def commit(self, qualified_name: str, base: int | None, changes: list[Change],
               message: str = "") -> DatasetVersion: ...


class Materializer(Protocol):
    def materialize(self, version: DatasetVersion) -> Path: ...


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


class FilesystemDatasetStore:
    """Blobs and version manifests under one directory (a shared volume in compose)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        (self.root / "blobs").mkdir(parents=True, exist_ok=True)
        (self.root / "refs").mkdir(parents=True, exist_ok=True)

    # -- blobs
    def blob_path(self, digest: str) -> Path:
        if len(digest) != 64 or not all(c in "0123456789abcdef" for c in digest):
            raise ValidationError(f"blob id {digest!r}: expected a sha256 hex digest")
        return self.root / "blobs" / digest[:2] / digest

    def put_file(self, path: Path) -> FileEntry:
        """Store a file's content once, however many datasets and paths hold it."""
        digest = sha256_file(path)
        target = self.blob_path(digest)
        if not target.exists():
            target.parent.mkdir(exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=target.parent)
            os.close(fd)
            shutil.copyfile(path, tmp)
            os.chmod(tmp, 0o444)
            os.replace(tmp, target)
        return FileEntry(digest, target.stat().st_size)

    def verify_blob(self, entry: FileEntry, path: str) -> Path:
        """The blob of ``entry``, after checking its content still hashes to its id."""
        blob = self.blob_path(entry.blob)
        if not blob.exists():
            raise NotFound(f"dataset file {path!r}: blob {entry.blob[:12]} is missing")
        if sha256_file(blob) != entry.blob:
            raise InternalError(f"dataset file {path!r}: blob {entry.blob[:12]} is corrupt "
                                "(its content no longer matches its hash); not served")
        return blob

    # -- versions
    def _dir(self, qualified_name: str) -> Path:
        DatasetRef.parse(qualified_name)
        return self.root / "refs" / qualified_name

    def list_datasets(self) -> list[str]:
        refs = self.root / "refs"
        return sorted(f"{ns.name}/{d.name}" for ns in refs.iterdir() if ns.is_dir()
                      for d in ns.iterdir() if (d / "HEAD").exists())

    def head(self, qualified_name: str) -> int | None:
        try:
            return int((self._dir(qualified_name) / "HEAD").read_text())
        except FileNotFoundError:
            return None

    def versions(self, qualified_name: str) -> list[int]:
        folder = self._dir(qualified_name) / "versions"
        if not folder.is_dir():
            return []
        return sorted(int(p.stem) for p in folder.glob("*.json"))

    def _load(self, qualified_name: str, version: int) -> DatasetVersion:
        path = self._dir(qualified_name) / "versions" / f"{version:08d}.json"
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise NotFound(f"dataset {qualified_name} has no version {version}; versions: "
                           f"{self.versions(qualified_name)}") from None
        ns, name = qualified_name.split("/")
        return DatasetVersion(ns, name, version,
                              {p: FileEntry(**e) for p, e in data["files"].items()},
                              data.get("parent"), data.get("created", 0.0),
                              data.get("message", ""))

    def resolve(self, ref: DatasetRef) -> DatasetVersion:
        head = self.head(ref.qualified_name)
        if head is None:
            known = self.list_datasets()
            raise NotFound(f"dataset {ref.qualified_name} does not exist; datasets: "
                           f"{known[:20]}")
        if ref.selector == LATEST:
            return self._load(ref.qualified_name, head)
        if ref.version_number is not None:
            return self._load(ref.qualified_name, ref.version_number)
        tag = self._dir(ref.qualified_name) / "tags" / ref.selector
        if not tag.exists():
            raise NotFound(f"dataset {ref.qualified_name} has no tag {ref.selector!r}")
        return self._load(ref.qualified_name, int(tag.read_text()))

    @contextmanager
    def _locked(self, qualified_name: str) -> Iterator[Path]:
        folder = self._dir(qualified_name)
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / ".lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield folder
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def commit(self, qualified_name: str, base: int | None, changes: list[Change],
               message: str = "") -> DatasetVersion:
        """Apply ``changes`` made against version ``base`` onto the current head."""
        with self._locked(qualified_name) as folder:
            head = self.head(qualified_name)
            head_files = self._load(qualified_name, head).files if head is not None else {}
            base_files = (head_files if base == head else
                          self._load(qualified_name, base).files if base is not None else {})
            files = dict(head_files)
            for change in changes:
                self._apply(qualified_name, change, files, base_files, head_files)
            version = (head or 0) + 1
            record = {"files": {p: vars(e) for p, e in sorted(files.items())}, "parent": head,
                      "created": time.time(), "message": message}
            (folder / "versions").mkdir(exist_ok=True)
            _write_atomic(folder / "versions" / f"{version:08d}.json", json.dumps(record))
            _write_atomic(folder / "HEAD", str(version))
        return self._load(qualified_name, version)

    def _apply(self, qualified_name: str, change: Change, files: dict[str, FileEntry],
               base_files: dict[str, FileEntry], head_files: dict[str, FileEntry]) -> None:
        path = clean_path(change.path)
        if change.kind is ChangeKind.APPEND:
            files[path] = self._appended(files.get(path), change.source)  # type: ignore[arg-type]
            return
        if base_files.get(path) != head_files.get(path):
            raise Conflict(f"dataset {qualified_name}: {path!r} was changed by another writer "
                           "since this call read it; nothing was committed")
        if change.kind is ChangeKind.DELETE:
            files.pop(path, None)
        else:
            files[path] = self.put_file(change.source)  # type: ignore[arg-type]

    def _appended(self, current: FileEntry | None, extra: Path) -> FileEntry:
        if current is None:
            return self.put_file(extra)
        fd, tmp = tempfile.mkstemp(dir=self.root)
        try:
            with os.fdopen(fd, "wb") as out:
                with open(self.blob_path(current.blob), "rb") as old:
                    shutil.copyfileobj(old, out, CHUNK)
                with open(extra, "rb") as new:
                    shutil.copyfileobj(new, out, CHUNK)
            return self.put_file(Path(tmp))
        finally:
            os.unlink(tmp)

    def push_directory(self, directory: Path, qualified_name: str,
                       message: str = "") -> DatasetVersion:
        """A new version holding exactly the files under ``directory``."""
        directory = Path(directory)
        if not directory.is_dir():
            raise NotFound(f"directory {str(directory)!r} does not exist")
        head = self.head(qualified_name)
        old = self._load(qualified_name, head).files if head is not None else {}
        changes = [Change(ChangeKind.WRITE, rel, directory / rel)
                   for rel in _walk_files(directory)]
        changes += [Change(ChangeKind.DELETE, rel) for rel in old
                    if not (directory / rel).is_file()]
        return self.commit(qualified_name, head, changes, message)


def _walk_files(directory: Path) -> list[str]:
    root = directory.resolve()
    out = []
    for path in sorted(directory.rglob("*")):
        if path.is_symlink() and not path.resolve().is_relative_to(root):
            raise ValidationError(f"{str(path)!r} is a symlink that leaves {str(directory)!r}")
        if path.is_file():
            out.append(path.relative_to(directory).as_posix())
    return out


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent)
    with os.fdopen(fd, "w") as out:
        out.write(text)
    os.replace(tmp, path)


class LocalMaterializer:
    """Dataset versions as read-only directory trees of hard links into the blob store,
    built once per version and reused by every call and instance of the worker."""

    def __init__(self, store: FilesystemDatasetStore, cache: str | os.PathLike[str]) -> None:
        self.store = store
        self.cache = Path(cache)
        self.cache.mkdir(parents=True, exist_ok=True)

    def materialize(self, version: DatasetVersion) -> Path:
        target = self.cache / version.namespace / version.name / str(version.version)
        if (target / ".brass-complete").exists():
            return target / "files"
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=".staging-"))
        for rel, entry in version.files.items():
            dest = staging / "files" / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            blob = self.store.verify_blob(entry, rel)
            try:
                os.link(blob, dest)
            except OSError:  # another filesystem: a copy is the only way
                shutil.copyfile(blob, dest)
                os.chmod(dest, 0o444)
        (staging / "files").mkdir(exist_ok=True)
        (staging / ".brass-complete").touch()
        try:
            os.rename(staging, target)
        except OSError:  # another process of this worker's host finished first
            shutil.rmtree(staging, ignore_errors=True)
        return target / "files"
