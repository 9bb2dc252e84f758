"""The transfer client of ``brass dataset push`` and ``pull`` (the protocol is described in
``brass_registry/dataset_api.py``).

Push goes through the tree in groups (a tar's worth of small files, or one large file): it
hashes a group, asks the gateway which of its blobs the store lacks and uploads only those,
two groups at a time so that hashing one overlaps with the server storing another; the
version is created from the manifest last. Every blob is stored on arrival, so a push that
was interrupted uploads only what is still missing when it is run again. Pull fetches the
manifest and then only the blobs whose files are not in the target folder yet, checking
each against its hash. Progress bars go to stderr.

On the gateway's own machine both go through its transfer socket instead
(``_local_transfer``): file descriptors are passed, not bytes, so the gateway reads the
files once to hash and store them, and a pull is copied inside the kernel.
``--transfer http`` (or ``BRASS_TRANSFER=http``) keeps to HTTP.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import quote

from ._bulk import bulk_connection
from ._client import Client, _error_of
from ._digest import CHUNK, ContentHash, content_digest, file_digest
from ._exceptions import InternalError, ValidationError
from ._local_transfer import MAX_FDS, LocalTransfer, mode_from_env
from ._references import DatasetRef
from ._resources import scan_tree
from ._tar import Data, TarFormatError, tar_members, tar_parts

BATCH_BYTES = 16 * 1024 * 1024   # a tar of small blobs, either way
BATCH_FILES = 1000
LARGE_FILE = 16 * 1024 * 1024    # sent or fetched alone, streamed
MISSING_QUERY = 10_000           # digests per "which are missing?" request
LOCAL_BATCH_BYTES = 64 * 1024 * 1024  # files per message over the transfer socket
THREADS = 2                      # HTTP requests at once
LOCAL_THREADS = 3                # transfer-socket connections at once: one more than the
                                 # cores here, so that no child waits on its client's turn
T = TypeVar("T")


@dataclass(frozen=True)
class LocalFile:
    path: str  # a string: a push or pull of 10,000 files makes 10,000 of these
    digest: str
    size: int


@dataclass(frozen=True)
class _Pushed:
    """One group of a push: its files, hashed, and what of them had to be uploaded."""

    files: list[LocalFile]
    uploaded_blobs: int
    uploaded_bytes: int


@dataclass
class PushReport:
    dataset: str
    version: int
    files: int
    bytes: int
    uploaded_blobs: int
    uploaded_bytes: int
    skipped_blobs: int


@dataclass
class PullReport:
    dataset: str
    version: int
    files: int
    bytes: int
    downloaded_blobs: int
    downloaded_bytes: int
    skipped_files: int


def human(size: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{size:.1f} GB"


def _batches(items: list[LocalFile], max_bytes: int | None = None,
             max_files: int | None = None) -> list[list[LocalFile]]:
    """Files grouped into tars of at most ``max_bytes`` / ``max_files`` each (default:
    BATCH_BYTES / BATCH_FILES; a large file makes a group of its own)."""
    max_bytes = BATCH_BYTES if max_bytes is None else max_bytes
    max_files = BATCH_FILES if max_files is None else max_files
    out: list[list[LocalFile]] = []
    current: list[LocalFile] = []
    size = 0
    for item in items:
        if item.size > LARGE_FILE:
            out.append([item])
            continue
        if current and (size + item.size > max_bytes or len(current) >= max_files):
            out.append(current)
            current, size = [], 0
        current.append(item)
        size += item.size
    return out + ([current] if current else [])


def _holds(path: str, digest: str, size: int) -> bool:
    """Whether the file at ``path`` holds the blob already (a pull keeps it then)."""
    try:
        if os.stat(path).st_size != size:
            return False
    except (FileNotFoundError, NotADirectoryError):
        return False
    return os.path.isfile(path) and file_digest(path, digest) == digest


def _write_file(path: str, data: memoryview) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        while data:
            data = data[os.write(fd, data):]
    finally:
        os.close(fd)


def _file_chunks(path: str | Path) -> Iterator[bytes]:
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            yield chunk


def _target(root: str, rel: str) -> str:
    """Where a dataset path lands under ``root``; a path that would leave it is refused."""
    parts = rel.split("/") if isinstance(rel, str) else [""]
    if "\x00" in rel or any(p in ("", ".", "..") for p in parts):
        raise ValidationError(f"the server sent a dataset path {rel!r} that is not clean")
    return f"{root}/{rel}"


def _write_verified(chunks: Iterator[bytes], digest: str, dest: Path, where: str) -> int:
    """Write streamed content to ``dest`` (its folder exists) if it hashes to ``digest``;
    the file appears complete or not at all."""
    tmp = dest.with_name(f".{dest.name}.{digest[:16]}.brass-pull")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    hashed, size = ContentHash(digest), 0
    try:
        try:
            for chunk in chunks:
                hashed.update(chunk)
                view = memoryview(chunk)
                while view:
                    view = view[os.write(fd, view):]
                size += len(chunk)
        finally:
            os.close(fd)
        if hashed.name() != digest:
            raise InternalError(f"{where}: the content received does not match its hash "
                                f"{digest[:12]}; nothing was written")
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return size


class _NoBar:
    """What ``--quiet`` shows: nothing (and tqdm is not imported for it)."""

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *_: Any) -> None:
        pass

    def update(self, _: int) -> None:
        pass


def _run_all(tasks: list[Callable[[], T]], on_done: Callable[[T], None],
             threads: int = THREADS) -> None:
    """Run ``tasks`` on ``threads`` threads, calling ``on_done`` (in this thread) with each
    result; the first error stops what has not started and is raised."""
    pool = ThreadPoolExecutor(threads)
    pending: set[Future[T]] = set()
    queue = list(reversed(tasks))
    try:
        while queue or pending:
            while queue and len(pending) < threads * 2:
                pending.add(pool.submit(queue.pop()))
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                on_done(future.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


class DatasetTransfer:
    """Push and pull over one ``Client``."""

    def __init__(self, client: Client, progress: bool = True,
                 transfer: str | None = None) -> None:
        self.client = client
        self.progress = progress
        self.mode = mode_from_env(transfer)
        self.bulk = bulk_connection(client)
        self.local: LocalTransfer | None = None

    def _open_local(self, ref: DatasetRef, mode: str, version: int | None = None) -> bool:
        """Use the gateway's transfer socket for this push or pull, if it can be."""
        if self.mode == "http" or self.bulk is None:
            return False
        self.local = LocalTransfer.offer(self._json, self.client.url, self.client.timeout_s,
                                         ref.namespace, ref.name, mode, version,
                                         required=self.mode == "local")
        return self.local is not None

    def _bulk(self, method: str, path: str, parts: list[Data] | None = None,
              json_body: Any = None, content_type: str = "application/x-tar") -> Any:
        """A request with a large body or answer: over the bulk connection when there is
        one, else through the client; the answer's body as a buffer."""
        if json_body is not None:
            parts, content_type = [json.dumps(json_body).encode()], "application/json"
        if self.bulk is None:
            return self.client._send(method, path, content=b"".join(parts or []),
                                     headers={"content-type": content_type}).content
        return self.bulk.request(method, path, parts or [],
                                 {"content-type": content_type}).body

    def _json(self, method: str, path: str, body: Any = None) -> Any:
        """A JSON request, over the bulk connection when there is one (it needs no httpx)."""
        if self.bulk is None:
            return self.client._send(method, path, json=body,
                                     headers={"accept": "application/json"}).json()
        return self.bulk.json(method, path, body)

    def close(self) -> None:
        if self.bulk is not None:
            self.bulk.close()
        if self.local is not None:
            self.local.close()
            self.local = None

    def _bar(self, total: int, desc: str) -> Any:
        if not self.progress:
            return _NoBar()
        from tqdm import tqdm

        return tqdm(total=total, unit="B", unit_scale=True, desc=desc, file=sys.stderr,
                    leave=False)

    # -- push
    def missing(self, ref: DatasetRef, digests: list[str]) -> list[str]:
        """Which of ``digests`` the object store lacks."""
        out: list[str] = []
        for start in range(0, len(digests), MISSING_QUERY):
            answer = self._json("POST", f"/v1/datasets/{ref.namespace}/{ref.name}/blobs/missing",
                                {"blobs": digests[start:start + MISSING_QUERY]})
            out += answer["missing"]
        return out

    def push(self, directory: Path, name: str, message: str = "",
             public: bool | None = None,
             on_batch: Callable[[int], None] | None = None) -> PushReport:
        """Make ``name`` (ns/name) hold exactly the files under ``directory``, as a new
        version; ``on_batch`` is called with the bytes of each group of files as it lands.

        Files go in groups (a tar's worth of small files, or one large file), each hashed,
        checked against the store and uploaded on a thread of its own, so that hashing the
        next group overlaps with the server storing the last one."""
        ref = DatasetRef.parse(name)
        if ref.qualified_name != name:
            raise ValidationError(f"push to {name!r}: name the dataset without a version "
                                  "(a push always makes a new one)")
        tree = scan_tree(Path(directory))
        items = [LocalFile(path, "", size) for path, size in tree.values()]
        by_path = {item.path: rel for rel, item in zip(tree, items)}
        files: dict[str, LocalFile] = {}
        report = PushReport(ref.qualified_name, 0, len(items), sum(i.size for i in items),
                            0, 0, 0)
        with self._bar(report.bytes, "pushing") as bar:
            def landed(group: _Pushed) -> None:
                files.update((by_path[f.path], f) for f in group.files)
                report.uploaded_blobs += group.uploaded_blobs
                report.uploaded_bytes += group.uploaded_bytes
                bar.update(sum(f.size for f in group.files))
                if on_batch is not None:
                    on_batch(group.uploaded_bytes)
            try:
                if self._open_local(ref, "push"):
                    assert self.local is not None
                    _run_all([partial(self._put_local, g)
                              for g in _batches(items, LOCAL_BATCH_BYTES, MAX_FDS)],
                             landed, LOCAL_THREADS)
                    made = self.local.commit({  # no HTTP, JSON or pydantic on the way
                        "files": {p: [files[p].digest, files[p].size] for p in tree},
                        "message": message, "public": public})
                else:
                    _run_all([partial(self._push_group, ref, g) for g in _batches(items)],
                             landed)
                    body: dict[str, Any] = {"files": {p: {"blob": files[p].digest,
                                                          "size": files[p].size}
                                                      for p in tree}, "message": message}
                    if public is not None:
                        body["public"] = public
                    made = self._json("POST",
                                      f"/v1/datasets/{ref.namespace}/{ref.name}/versions", body)
            finally:
                self.close()
        report.version = made["version"]
        report.skipped_blobs = max(0, len({f.digest for f in files.values()})
                                   - report.uploaded_blobs)
        return report

    def _push_group(self, ref: DatasetRef, group: list[LocalFile]) -> _Pushed:
        if len(group) == 1 and group[0].size > LARGE_FILE:  # streamed, never all in memory
            large = LocalFile(group[0].path, file_digest(group[0].path), group[0].size)
            if not self.missing(ref, [large.digest]):
                return _Pushed([large], 0, 0)
            self.client._send("PUT", f"/v1/blobs/{large.digest}",
                              content=_file_chunks(large.path),
                              headers={"content-type": "application/octet-stream"})
            return _Pushed([large], 1, large.size)
        contents = {f.path: Path(f.path).read_bytes() for f in group}  # read once
        hashed = [LocalFile(f.path, content_digest(contents[f.path]),
                            len(contents[f.path])) for f in group]
        unique = {f.digest: f for f in hashed}
        absent = [unique[d] for d in self.missing(ref, list(unique))]
        if absent:
            self._bulk("POST", "/v1/blobs",
                       tar_parts([(f.digest, contents[f.path]) for f in absent]))
        return _Pushed(hashed, len(absent), sum(f.size for f in absent))

    def _put_local(self, group: list[LocalFile]) -> _Pushed:
        assert self.local is not None
        stored = self.local.put([f.path for f in group])
        files = [LocalFile(f.path, digest, size) for f, (digest, size, _) in zip(group, stored)]
        new = [f for f, (_, _, fresh) in zip(files, stored) if fresh]
        return _Pushed(files, len(new), sum(f.size for f in new))

    # -- pull
    def pull(self, name: str, directory: Path) -> PullReport:
        """Make ``directory`` hold the files of ``name`` (ns/name[@version]); files already
        there with the right content are kept, others are fetched and checked."""
        ref = DatasetRef.parse(name)
        manifest = self._json("GET", f"/v1/datasets/{ref.namespace}/{ref.name}/{ref.selector}")
        Path(directory).mkdir(parents=True, exist_ok=True)
        root = os.fspath(directory)
        base = f"/v1/datasets/{ref.namespace}/{ref.name}/{manifest['version']}"
        files: dict[str, dict[str, Any]] = manifest["files"]
        wanted: dict[str, list[str]] = {}
        sizes: dict[str, int] = {}
        folders: dict[str, bool] = {}  # folder -> whether it exists (a new one holds nothing)
        for rel, entry in files.items():
            target = _target(root, rel)
            folder = os.path.dirname(target)
            if folder not in folders:
                folders[folder] = os.path.isdir(folder)
            if not (folders[folder] and _holds(target, entry["blob"], entry["size"])):
                wanted.setdefault(entry["blob"], []).append(target)
                sizes[entry["blob"]] = entry["size"]
        for folder, exists in folders.items():
            if not exists:
                os.makedirs(folder, exist_ok=True)
        needed = [LocalFile(paths[0], d, sizes[d]) for d, paths in wanted.items()]
        tasks: list[Callable[[], int]]
        if needed and self._open_local(ref, "pull", manifest["version"]):
            tasks = [partial(self._get_local, b)
                     for b in _batches(needed, LOCAL_BATCH_BYTES, MAX_FDS)]
        else:
            tasks = [partial(self._fetch_one, base, root, b[0]) if b[0].size > LARGE_FILE
                     else partial(self._fetch_batch, base, b) for b in _batches(needed)]
        with self._bar(sum(sizes.values()), "pulling") as bar:
            try:
                _run_all(tasks, bar.update, THREADS if self.local is None else LOCAL_THREADS)
            finally:
                self.close()
        for paths in wanted.values():
            for extra in paths[1:]:  # identical files: fetched once, copied here
                shutil.copyfile(paths[0], extra)
        skipped = len(files) - sum(len(p) for p in wanted.values())
        return PullReport(manifest["dataset"], manifest["version"], len(files),
                          sum(e["size"] for e in files.values()), len(needed),
                          sum(sizes.values()), skipped)

    def _get_local(self, batch: list[LocalFile]) -> int:
        """Files written by the gateway from verified blobs; on an error none of the batch
        is left behind."""
        assert self.local is not None
        try:
            written = self.local.get([f.digest for f in batch], [f.path for f in batch])
            short = [f for f, n in zip(batch, written) if n != f.size]
            if short or len(written) != len(batch):
                raise InternalError(f"pull: {short[0].path if short else 'a file'} arrived "
                                    "with a size other than its manifest's")
        except BaseException:
            for f in batch:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(f.path)
            raise
        return sum(f.size for f in batch)

    def _fetch_batch(self, base: str, batch: list[LocalFile]) -> int:
        body = self._bulk("POST", f"{base}/blobs", json_body={"blobs": [f.digest for f in batch]})
        targets = {f.digest: f.path for f in batch}
        try:
            members = list(tar_members(memoryview(body)))
        except TarFormatError as exc:
            raise InternalError(f"pull: the server's answer: {exc}") from None
        for name, data in members:
            if name not in targets:
                raise InternalError(f"pull: the server sent {name!r}, which was not asked "
                                    "for")
            if content_digest(data, name) != name:
                raise InternalError(f"pull: blob {name[:12]} arrived corrupt; nothing of it "
                                    "was written")
            # Checked before it is written: no temporary file is needed (a pull cut short
            # leaves at worst a partial file, which the next pull replaces).
            _write_file(targets.pop(name), data)
        if targets:
            raise InternalError(f"pull: the server left out {len(targets)} blob(s)")
        return sum(f.size for f in batch)

    def _fetch_one(self, base: str, root: str, item: LocalFile) -> int:
        rel = os.path.relpath(item.path, root).replace(os.sep, "/")
        with self.client.http.stream("GET", f"{base}/files/{quote(rel)}") as response:
            if response.status_code >= 400:
                response.read()
                raise _error_of(response)
            return _write_verified(response.iter_bytes(CHUNK), item.digest, Path(item.path),
                                   f"file {rel!r}")
