"""Dataset versions: immutable manifests of files in the object store (contract 4 of
DESIGN.md).

A dataset ``ns/name`` is a sequence of versions 1, 2, 3, ...; each is an immutable JSON
record (path -> blob and size, parent, time, author, message) under
``<root>/refs/<ns>/<name>/versions/``, next to the dataset's tags and settings (its
``public`` flag). The files' content lives in a ``BlobStore`` (``blobs.py``).

The head moves by compare-and-swap, without locks: version ``head + 1`` is created with
``link(2)``, which fails when another writer created it first (on a local disk and on NFS
alike). The loser re-reads the head, rebases its change-set onto it and tries again: appends
merge, while a whole-file write or delete of a path that another writer changed since the
loser's base fails with 409 and commits nothing.
"""

from __future__ import annotations

import json
import os
import random
import tempfile
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from brass._digest import ContentHash
from brass._exceptions import BadRequest, Conflict, NotFound, ValidationError
from brass._references import LATEST, DatasetRef
from brass._resources import Change, ChangeKind, clean_path, dataset_tree

from .blobs import CHUNK, BlobStore, FilesystemBlobStore, blob_store_from_env, corrupt
from .deferred import pending

MAX_COMMIT_ATTEMPTS = 200
MAX_MESSAGE_CHARS = 10_000  # of a version's message
CACHED_FILE_ENTRIES = 500_000  # versions are immutable: parsed manifests are kept this long


@dataclass(frozen=True)
class FileEntry:
    blob: str  # the content's digest (brass._digest): the blob's name in the object store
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
    author: str = ""
    rebased: int = 0  # how often the head moved under this commit before it landed

    @property
    def qualified_name(self) -> str:
        return f"{self.namespace}/{self.name}"

    @property
    def size(self) -> int:
        return sum(e.size for e in self.files.values())

    def summary(self) -> dict[str, Any]:
        return {"version": self.version, "parent": self.parent, "created": self.created,
                "message": self.message, "author": self.author, "rebased": self.rebased,
                "files": len(self.files), "size": self.size}

    def __str__(self) -> str:
        return f"{self.qualified_name}@{self.version}"


@dataclass(frozen=True)
class DatasetInfo:
    dataset: str
    head: int
    public: bool
    tags: dict[str, int]


@dataclass(frozen=True)
class DatasetDiff:
    """What changed from ``old`` to ``new``: paths added, removed, and changed content."""

    old: DatasetVersion
    new: DatasetVersion
    added: list[str]
    removed: list[str]
    changed: list[str]

    def to_json(self) -> dict[str, Any]:
        return {"from": str(self.old), "to": str(self.new),
                "added": {p: self.new.files[p].size for p in self.added},
                "removed": {p: self.old.files[p].size for p in self.removed},
                "changed": {p: [self.old.files[p].size, self.new.files[p].size]
                            for p in self.changed}}


def diff_versions(old: DatasetVersion, new: DatasetVersion) -> DatasetDiff:
    return DatasetDiff(old, new, sorted(set(new.files) - set(old.files)),
                       sorted(set(old.files) - set(new.files)),
                       sorted(p for p in set(old.files) & set(new.files)
                              if old.files[p] != new.files[p]))


class DatasetStore(Protocol):
    blobs: BlobStore

    def resolve(self, ref: DatasetRef) -> DatasetVersion: ...

    def versions(self, qualified_name: str) -> list[int]: ...

    def list_datasets(self) -> list[str]: ...

    def info(self, qualified_name: str) -> DatasetInfo: ...

    def commit(self, qualified_name: str, base: int | None, changes: list[Change],
               message: str = "", author: str = "") -> DatasetVersion: ...

    def create_version(self, qualified_name: str, files: dict[str, FileEntry],
                       message: str = "", author: str = "",
                       public: bool | None = None) -> DatasetVersion: ...

    def tag(self, qualified_name: str, tag: str, version: int, force: bool = False) -> None: ...


def upload_path(path: str) -> str:
    """A path as an upload may name it: relative, inside the dataset root, normalized."""
    if not isinstance(path, str) or not path or "\x00" in path or "\\" in path:
        raise ValidationError(f"dataset path {path!r}: expected a relative POSIX path")
    if path.startswith("/"):
        raise ValidationError(f"dataset path {path!r} is absolute; paths are relative to the "
                              "dataset root")
    parts = path.split("/")  # string work: this runs for every file of every push
    if ".." in parts:
        raise ValidationError(f"dataset path {path!r} leaves the dataset root ('..')")
    if "" in parts or "." in parts:
        raise ValidationError(f"dataset path {path!r} is not normalized; send "
                              f"{clean_path(path)!r}")
    return path


# Records are readable like the blobs beside them: workers that run as another user than
# the platform (its group) read them; the folders around them decide who else may.
RECORD_MODE = 0o644


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-")
    os.fchmod(fd, RECORD_MODE)
    with os.fdopen(fd, "w") as out:
        out.write(text)
    os.replace(tmp, path)


def _check_tag(qualified_name: str, tag: str) -> str:
    ref = DatasetRef.parse(f"{qualified_name}@{tag}")
    if ref.version_number is not None or ref.selector == LATEST:
        raise ValidationError(f"tag {tag!r}: numbers and 'latest' already name versions; "
                              "pick a name that starts with a letter")
    return ref.selector


class FilesystemDatasetStore:
    """Version records under one directory (the Brass home, a shared volume in compose);
    blobs in ``blobs`` (by default ``<root>/blobs`` on the same disk)."""

    def __init__(self, root: str | os.PathLike[str], blobs: BlobStore | None = None,
                 before_swap: Callable[[], None] | None = None) -> None:
        self.root = Path(root)
        self.blobs: BlobStore = blobs if blobs is not None else FilesystemBlobStore(
            self.root / "blobs")
        self.refs = self.root / "refs"
        self.refs.mkdir(parents=True, exist_ok=True)
        # Runs between reading the head and swapping it: tests widen the race with it.
        self.before_swap = before_swap
        self._cache: OrderedDict[tuple[str, int], DatasetVersion] = OrderedDict()
        self._cached_entries = 0
        self._lock = threading.Lock()

    # -- blobs
    def blob_path(self, digest: str) -> Path:
        """Where a blob lives on disk (filesystem object stores only)."""
        if not isinstance(self.blobs, FilesystemBlobStore):
            raise BadRequest(f"blobs live in {self.blobs.describe()}, not on this disk")
        return self.blobs.path(digest)

    def put_file(self, path: Path) -> FileEntry:
        blob = self.blobs.put_file(path)
        return FileEntry(blob.digest, blob.size)

    # -- reading
    def _dir(self, qualified_name: str) -> Path:
        ref = DatasetRef.parse(qualified_name)
        if ref.qualified_name != qualified_name:
            raise BadRequest(f"{qualified_name!r} names a version; expected 'ns/name'")
        return self.refs / ref.namespace / ref.name

    def _record(self, qualified_name: str, version: int) -> Path:
        return self._dir(qualified_name) / "versions" / f"{version:08d}.json"

    def list_datasets(self) -> list[str]:
        return sorted(f"{ns.name}/{d.name}" for ns in self.refs.iterdir() if ns.is_dir()
                      for d in ns.iterdir() if (d / "versions" / f"{1:08d}.json").exists())

    def head(self, qualified_name: str) -> int | None:
        """The newest version. ``HEAD`` is only a hint (writers race to update it); the
        truth is the highest version record, found by probing past the hint."""
        folder = self._dir(qualified_name)
        try:
            head = int((folder / "HEAD").read_text())
        except (FileNotFoundError, ValueError):
            head = 0
        while (folder / "versions" / f"{head + 1:08d}.json").exists():
            head += 1
        return head or None

    def versions(self, qualified_name: str) -> list[int]:
        return list(range(1, (self.head(qualified_name) or 0) + 1))

    def _unknown(self, qualified_name: str) -> NotFound:
        return unknown_dataset(self.root, qualified_name, self.list_datasets())

    def _load(self, qualified_name: str, version: int) -> DatasetVersion:
        key = (qualified_name, version)
        with self._lock:
            cached = self._cache.get(key)
            if cached is not None:
                self._cache.move_to_end(key)
                return cached
        try:
            data = json.loads(self._record(qualified_name, version).read_text())
        except FileNotFoundError:
            head = self.head(qualified_name)
            if head is None:
                raise self._unknown(qualified_name) from None
            raise NotFound(f"dataset {qualified_name} has no version {version}; its versions "
                           f"are 1 to {head}") from None
        ns, name = qualified_name.split("/")
        loaded = DatasetVersion(ns, name, version,
                                {p: FileEntry(**e) for p, e in data["files"].items()},
                                data.get("parent"), data.get("created", 0.0),
                                data.get("message", ""), data.get("author", ""),
                                data.get("rebased", 0))
        self._remember(key, loaded)
        return loaded

    def _remember(self, key: tuple[str, int], version: DatasetVersion) -> None:
        with self._lock:
            if key not in self._cache:
                self._cache[key] = version
                self._cached_entries += len(version.files) + 1
            while self._cached_entries > CACHED_FILE_ENTRIES and len(self._cache) > 1:
                _, dropped = self._cache.popitem(last=False)
                self._cached_entries -= len(dropped.files) + 1

    def resolve(self, ref: DatasetRef) -> DatasetVersion:
        """The version ``ref`` names: latest, a number, or a tag (404 naming what exists)."""
        head = self.head(ref.qualified_name)
        if head is None:
            raise self._unknown(ref.qualified_name)
        if ref.selector == LATEST:
            return self._load(ref.qualified_name, head)
        if ref.version_number is not None:
            return self._load(ref.qualified_name, ref.version_number)
        tags = self.tags(ref.qualified_name)
        if ref.selector not in tags:
            raise NotFound(f"dataset {ref.qualified_name} has no tag {ref.selector!r}; its "
                           f"tags: {sorted(tags)[:20]}")
        return self._load(ref.qualified_name, tags[ref.selector])

    def history(self, qualified_name: str, limit: int = 100) -> list[DatasetVersion]:
        """The newest ``limit`` versions, newest first."""
        head = self.head(qualified_name)
        if head is None:
            raise self._unknown(qualified_name)
        return [self._load(qualified_name, v) for v in range(head, max(0, head - limit), -1)]

    # -- tags and settings
    def tags(self, qualified_name: str) -> dict[str, int]:
        folder = self._dir(qualified_name) / "tags"
        if not folder.is_dir():
            return {}
        return {p.name: int(p.read_text()) for p in sorted(folder.iterdir())
                if not p.name.startswith(".")}

    def tag(self, qualified_name: str, tag: str, version: int, force: bool = False) -> None:
        """Name ``version`` ``tag``; moving an existing tag needs ``force`` (else 409)."""
        tag = _check_tag(qualified_name, tag)
        self._load(qualified_name, version)  # 404 for an unknown version
        current = self.tags(qualified_name).get(tag)
        if current == version:
            return
        if current is not None and not force:
            raise Conflict(f"tag {tag!r} of {qualified_name} already names version {current};"
                           " move it with --force (force=true)")
        folder = self._dir(qualified_name) / "tags"
        folder.mkdir(exist_ok=True)
        _write_atomic(folder / tag, str(version))

    def is_public(self, qualified_name: str) -> bool:
        try:
            settings = json.loads((self._dir(qualified_name) / "settings.json").read_text())
        except FileNotFoundError:
            return True
        return bool(settings.get("public", True))

    def set_public(self, qualified_name: str, public: bool) -> None:
        folder = self._dir(qualified_name)
        folder.mkdir(parents=True, exist_ok=True)
        _write_atomic(folder / "settings.json", json.dumps({"public": public}))

    def info(self, qualified_name: str) -> DatasetInfo:
        head = self.head(qualified_name)
        if head is None:
            raise self._unknown(qualified_name)
        return DatasetInfo(qualified_name, head, self.is_public(qualified_name),
                           self.tags(qualified_name))

    # -- writing
    def create_version(self, qualified_name: str, files: dict[str, FileEntry],
                       message: str = "", author: str = "",
                       public: bool | None = None) -> DatasetVersion:
        """A new version holding exactly ``files``, whose blobs must be stored already
        (a push uploads them first); whatever the head was, this becomes the head."""
        checked = {upload_path(p): e for p, e in files.items()}
        wanted = list(dict.fromkeys(e.blob for e in checked.values()))
        sizes = self.blobs.sizes(wanted)  # one look per blob, at what is stored and its size
        absent = [d for d in wanted if d not in sizes]
        if absent:
            raise ValidationError(f"dataset {qualified_name}: {len(absent)} blob(s) are not in "
                                  f"the object store, e.g. {absent[:5]}; upload them first "
                                  "(PUT /v1/blobs/{digest})", missing=absent[:1000])
        wrong = sorted(p for p, e in checked.items() if sizes[e.blob] != e.size)
        if wrong:
            raise ValidationError(f"dataset {qualified_name}: the sizes given for {wrong[:5]} "
                                  "differ from their blobs'")
        if public is not None:
            self.set_public(qualified_name, public)
        return self._swap(qualified_name, lambda head: dict(checked), message, author)

    def push_directory(self, directory: Path, qualified_name: str, message: str = "",
                       author: str = "", public: bool | None = None) -> DatasetVersion:
        """A new version holding exactly the files under ``directory`` (on this machine)."""
        files = {rel: self.put_file(path) for rel, path in dataset_tree(directory).items()}
        return self.create_version(qualified_name, files, message, author, public)

    def commit(self, qualified_name: str, base: int | None, changes: list[Change],
               message: str = "", author: str = "") -> DatasetVersion:
        """Apply ``changes``, made against version ``base``, onto the head as it is when the
        swap succeeds (rebased and retried as often as other writers move it)."""
        base_files = self._load(qualified_name, base).files if base is not None else {}
        written = {c.path: self.put_file(c.source) for c in changes  # type: ignore[arg-type]
                   if c.kind is ChangeKind.WRITE}

        def rebased(head: int | None) -> dict[str, FileEntry]:
            head_files = self._load(qualified_name, head).files if head is not None else {}
            files = dict(head_files)
            for change in changes:
                self._apply(qualified_name, change, files, base_files, head_files, written)
            return files

        return self._swap(qualified_name, rebased, message, author)

    def _apply(self, qualified_name: str, change: Change, files: dict[str, FileEntry],
               base_files: dict[str, FileEntry], head_files: dict[str, FileEntry],
               written: dict[str, FileEntry]) -> None:
        path = clean_path(change.path)
        if change.kind is ChangeKind.APPEND:
            files[path] = self._appended(files.get(path), change.source, path)  # type: ignore
            return
        if base_files.get(path) != head_files.get(path):
            raise Conflict(f"dataset {qualified_name}: {path!r} was changed by another writer "
                           "since this call read it; nothing was committed")
        if change.kind is ChangeKind.DELETE:
            files.pop(path, None)
        else:
            files[path] = written[change.path]

    def _blob_chunks(self, digest: str, where: str) -> Iterator[bytes]:
        local = self.blobs.local_path(digest)
        if local is None:
            yield self.blobs.read(digest, where)
            return
        hashed = ContentHash(digest)
        with open(local, "rb") as f:
            while chunk := f.read(CHUNK):
                hashed.update(chunk)
                yield chunk
        if hashed.name() != digest:
            raise corrupt(digest, where)

    def _appended(self, current: FileEntry | None, extra: Path, path: str) -> FileEntry:
        if current is None:
            return self.put_file(extra)
        writer = self.blobs.writer()
        try:
            for chunk in self._blob_chunks(current.blob, f"dataset file {path!r}"):
                writer.write(chunk)
            with open(extra, "rb") as new:
                while chunk := new.read(CHUNK):
                    writer.write(chunk)
        except BaseException:
            writer.abort()
            raise
        blob = writer.commit()
        return FileEntry(blob.digest, blob.size)

    def _swap(self, qualified_name: str, build: Callable[[int | None], dict[str, FileEntry]],
              message: str, author: str) -> DatasetVersion:
        """Compare-and-swap the head: version ``head + 1`` built from the head, retried with
        a growing random pause while other writers win the race."""
        folder = self._dir(qualified_name)
        for attempt in range(MAX_COMMIT_ATTEMPTS):
            head = self.head(qualified_name)
            files = build(head)
            if self.before_swap is not None:
                self.before_swap()
            ordered, created = dict(sorted(files.items())), time.time()
            record = {"files": {p: vars(e) for p, e in ordered.items()}, "parent": head,
                      "created": created, "message": message, "author": author,
                      "rebased": attempt}
            version = (head or 0) + 1
            if self._create_record(folder, version, record):
                namespace, name = qualified_name.split("/")
                made = DatasetVersion(namespace, name, version, ordered, head, created,
                                      message, author, attempt)
                self._remember((qualified_name, version), made)  # not read back from disk
                return made
            time.sleep(random.uniform(0, min(0.05, 0.0005 * 2 ** attempt)))
        raise Conflict(f"dataset {qualified_name}: other writers moved the head "
                       f"{MAX_COMMIT_ATTEMPTS} times while this change was being committed; "
                       "nothing was committed, try again")

    @staticmethod
    def _create_record(folder: Path, version: int, record: dict[str, Any]) -> bool:
        """Write version ``version`` unless it exists: the compare-and-swap of the head."""
        versions = folder / "versions"
        versions.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=versions, prefix=".tmp-")
        os.fchmod(fd, RECORD_MODE)
        try:
            with os.fdopen(fd, "w") as out:
                out.write(json.dumps(record))  # dumps: the C encoder (dump's is Python)
            os.link(tmp, versions / f"{version:08d}.json")
        except FileExistsError:
            return False
        finally:
            os.unlink(tmp)
        _write_atomic(folder / "HEAD", str(version))
        return True


def unknown_dataset(root: Path | None, qualified_name: str, names: list[str]) -> NotFound:
    """The 404 of a dataset not in the store at ``root``, listing ``names``; one that the
    platform is still making in the background (``deferred.py``) is named as such."""
    if root is not None and qualified_name in pending(Path(root).parent):
        return NotFound(f"dataset {qualified_name} is still being prepared by brass up in "
                        "the background (minutes the first time; its progress is in "
                        "logs/bundled.log of the platform's home): try again later")
    return NotFound(f"dataset {qualified_name} does not exist; datasets: {names[:20]}")


def open_dataset_store(root: Path) -> FilesystemDatasetStore:
    """The dataset store of an installation, with the object store it is configured for
    (``BRASS_BLOB_STORE``)."""
    return FilesystemDatasetStore(root, blob_store_from_env(root))
