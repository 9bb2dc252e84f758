"""Data resources as a method sees them (``self.data_resources[name]``).

A read-only resource is a materialised dataset version: a directory of read-only files that
the worker built once and shares between calls. A writable resource reads the same files but
records every write in a change-set (appends kept apart from whole-file writes) that the
worker commits as a new dataset version when the call succeeds (contract 4 of DESIGN.md).
"""

from __future__ import annotations

import io
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path, PurePosixPath
from typing import IO, Any

from ._exceptions import Forbidden, NotFound, ValidationError


def clean_path(path: str, where: str = "path") -> str:
    """A dataset-relative POSIX path without ``..``; a leading '/' means the dataset root."""
    if not isinstance(path, str) or "\x00" in path:
        raise ValidationError(f"{where}: expected a path string, got {path!r}")
    parts = [p for p in PurePosixPath(path).parts if p not in ("/", ".")]
    if any(p == ".." for p in parts):
        raise ValidationError(f"{where} {path!r}: '..' may not leave the dataset root")
    return "/".join(parts)


def dataset_tree(directory: Path) -> dict[str, Path]:
    """The files under ``directory`` as dataset path -> local file, in path order (what a
    push uploads); see ``scan_tree``."""
    return {rel: Path(path) for rel, (path, _) in scan_tree(directory).items()}


def scan_tree(directory: Path) -> dict[str, tuple[str, int]]:
    """The files under ``directory`` as dataset path -> (local file, size), in path order.
    Symlinks that stay inside the tree are followed and stored as the files they point
    to; one that leaves the tree is refused, so a push never shares more than the folder
    the user named. One ``scandir`` per folder and one ``stat`` per file: a tree of
    10,000 files takes tens of milliseconds."""
    root = os.fspath(directory)
    if not os.path.isdir(root):
        raise NotFound(f"directory {root!r} does not exist")
    real_root = os.path.realpath(root)
    inside = real_root.rstrip(os.sep) + os.sep

    def leaves(path: str) -> ValidationError:
        return ValidationError(f"{path!r} is a symlink that leaves {root!r}; copy what it "
                               "points to into the tree to push it")

    files: dict[str, tuple[str, int]] = {}  # strings: a Path costs more than its stat
    # (folder, its dataset path + "/", its real path, the real paths of the folders above)
    stack: list[tuple[str, str, str, frozenset[str]]] = [(root, "", real_root, frozenset())]
    while stack:
        folder, prefix, real, above = stack.pop()
        with os.scandir(folder) as entries:
            for entry in entries:
                link = entry.is_symlink()
                target = os.path.realpath(entry.path) if link else ""
                if link and target != real_root and not target.startswith(inside):
                    raise leaves(entry.path)
                if entry.is_dir():
                    child_real = target or os.path.join(real, entry.name)
                    if child_real in above or child_real == real:
                        continue  # a symlink loop back to a folder above: walked already
                    stack.append((entry.path, f"{prefix}{entry.name}/", child_real,
                                  above | {real}))
                elif entry.is_file():
                    files[prefix + entry.name] = (entry.path, entry.stat().st_size)
                else:
                    raise ValidationError(f"{entry.path!r} is not a regular file (a broken "
                                          "symlink, a socket or a device); remove it to push")
    return dict(sorted(files.items()))


class ChangeKind(str, Enum):
    WRITE = "write"
    APPEND = "append"
    DELETE = "delete"


@dataclass
class Change:
    kind: ChangeKind
    path: str
    source: Path | None = None  # file holding the new content or the appended bytes


@dataclass
class DataResource:
    """A mapped dataset version, read-only."""

    name: str
    dataset: str
    version: int
    root: Path
    writable: bool = False

    def _resolve(self, path: str) -> Path:
        rel = clean_path(path, f"data resource {self.name!r}: path")
        return self.root / rel if rel else self.root

    def _missing(self, path: str) -> NotFound:
        top = sorted(os.listdir(self.root)) if self.root.is_dir() else []
        return NotFound(f"data resource {self.name!r} ({self.dataset}@{self.version}) has no "
                        f"{path!r}; its top level holds {top[:20]}")

    def get_file_path_for(self, path: str) -> str:
        """A local path (file or directory) for ``path`` inside the dataset."""
        local = self._resolve(path)
        if not local.exists():
            raise self._missing(path)
        return str(local)

    def exists(self, path: str) -> bool:
        return self._resolve(path).exists()

    def listdir(self, path: str = "/") -> list[str]:
        local = self._resolve(path)
        if not local.is_dir():
            raise self._missing(path)
        return sorted(os.listdir(local))

    def _read_only(self) -> Forbidden:
        return Forbidden(f"data resource {self.name!r} ({self.dataset}@{self.version}) is "
                         "read-only; declare it with @data_resource(..., writable=True) to "
                         "write; nothing was changed")

    def open(self, path: str, mode: str = "rb") -> IO[Any]:
        if any(c in mode for c in "wax+"):
            raise self._read_only()
        local = self._resolve(path)
        if not local.is_file():
            raise self._missing(path)
        return open(local, mode)

    def remove(self, path: str) -> None:
        raise self._read_only()

    def checkpoint(self) -> int:
        raise self._read_only()


@dataclass
class WritableResource(DataResource):
    """A dataset version plus the changes one call makes to it."""

    changes: dict[str, Change] = field(default_factory=dict)
    # The call's changed files until they are committed: a temporary directory made on the
    # first write (most calls only read) and removed by ``discard``.
    scratch: Path | None = None
    # Set by the worker: commits a change-set and returns (new version, its local root).
    committer: Callable[[list[Change]], tuple[int, Path]] | None = None

    def checkpoint(self) -> int:
        """Commit the changes so far as a new dataset version, so the progress of long work
        survives a later failure; the call goes on from that version."""
        if self.committer is None:
            raise Forbidden(f"data resource {self.name!r} cannot commit outside a call")
        if self.changes:
            self.version, self.root = self.committer(list(self.changes.values()))
            self.changes = {}
        return self.version

    def _current(self, rel: str) -> Path | None:
        change = self.changes.get(rel)
        if change is not None:
            return None if change.kind is ChangeKind.DELETE else change.source
        local = self.root / rel
        return local if local.exists() else None

    def exists(self, path: str) -> bool:
        rel = clean_path(path)
        change = self.changes.get(rel)
        if change is not None:
            return change.kind is not ChangeKind.DELETE
        return (self.root / rel).exists()

    def open(self, path: str, mode: str = "rb") -> IO[Any]:
        rel = clean_path(path, f"data resource {self.name!r}: path")
        if not rel:
            raise ValidationError(f"data resource {self.name!r}: cannot open the root")
        if "a" in mode:
            return self._open_append(rel, mode)
        if any(c in mode for c in "wx+"):
            return self._open_write(rel, mode)
        current = self._current(rel)
        if current is None or not current.is_file():
            raise self._missing(path)
        change = self.changes.get(rel)
        if change is not None and change.kind is ChangeKind.APPEND:
            # Reading an appended file sees the base content plus this call's appends.
            base = (self.root / rel).read_bytes() if (self.root / rel).exists() else b""
            data = base + change.source.read_bytes()  # type: ignore[union-attr]
            return io.BytesIO(data) if "b" in mode else io.StringIO(data.decode())
        return open(current, mode)

    def _scratch_file(self) -> Path:
        if self.scratch is None:
            self.scratch = Path(tempfile.mkdtemp(prefix="brass-rw-"))
        fd, name = tempfile.mkstemp(dir=self.scratch)
        os.close(fd)
        return Path(name)

    def _content(self, rel: str) -> bytes | None:
        """What the file holds now for this call: base, plus this call's changes."""
        if not self.exists(rel):
            return None
        with self.open(rel, "rb") as f:
            return bytes(f.read())

    def _open_write(self, rel: str, mode: str) -> IO[Any]:
        target = self._scratch_file()
        if "+" in mode and "w" not in mode:
            current = self._content(rel)
            if current is not None:
                target.write_bytes(current)
        self.changes[rel] = Change(ChangeKind.WRITE, rel, target)
        return open(target, mode.replace("x", "w"))

    def _open_append(self, rel: str, mode: str) -> IO[Any]:
        change = self.changes.get(rel)
        if change is not None and change.kind is ChangeKind.DELETE:
            # Removed earlier in this call: the file starts again from nothing.
            change = Change(ChangeKind.WRITE, rel, self._scratch_file())
            self.changes[rel] = change
        elif change is None:
            change = Change(ChangeKind.APPEND, rel, self._scratch_file())
            self.changes[rel] = change
        return open(change.source, mode)  # type: ignore[arg-type]

    def remove(self, path: str) -> None:
        rel = clean_path(path, f"data resource {self.name!r}: path")
        if not self.exists(rel):
            raise self._missing(path)
        self.changes[rel] = Change(ChangeKind.DELETE, rel)

    def discard(self) -> None:
        self.changes.clear()
        if self.scratch is not None:
            shutil.rmtree(self.scratch, ignore_errors=True)
            self.scratch = None
