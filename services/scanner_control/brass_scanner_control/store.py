"""Where an object's files live: a local folder, or a folder inside a Brass data resource.
Both take dataset-relative POSIX paths and refuse any that would leave their root."""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath
from typing import Protocol

from brass import DataResource

from .errors import LayoutError, ScanInputError


def relative_path(path: str, where: str = "path") -> str:
    """``path`` as a clean relative POSIX path that stays inside its root."""
    if not isinstance(path, str) or not path or "\x00" in path:
        raise ScanInputError(f"{where}: expected a relative path, got {path!r}")
    parts = [p for p in PurePosixPath(path).parts if p not in ("/", ".")]
    if not parts or any(p == ".." for p in parts):
        raise ScanInputError(f"{where} {path!r}: expected a path inside the dataset, "
                             "without '..'")
    return "/".join(parts)


class FileStore(Protocol):
    """A tree of files addressed by relative paths."""

    def read_bytes(self, path: str) -> bytes: ...

    def write_bytes(self, path: str, data: bytes) -> None: ...

    def exists(self, path: str) -> bool: ...

    def listdir(self, path: str) -> list[str]: ...

    def checkpoint(self) -> None: ...

    def describe(self, path: str) -> str: ...


class LocalFolder:
    """Files under a directory on this machine."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def _local(self, path: str) -> Path:
        return self.root / relative_path(path)

    def describe(self, path: str) -> str:
        return str(self.root if path in ("", ".") else self._local(path))

    def read_bytes(self, path: str) -> bytes:
        local = self._local(path)
        if not local.is_file():
            raise LayoutError(f"{local}: file is missing")
        return local.read_bytes()

    def write_bytes(self, path: str, data: bytes) -> None:
        local = self._local(path)
        local.parent.mkdir(parents=True, exist_ok=True)
        tmp = local.with_name(local.name + ".part")
        tmp.write_bytes(data)
        os.replace(tmp, local)

    def exists(self, path: str) -> bool:
        return self._local(path).exists()

    def listdir(self, path: str) -> list[str]:
        local = self.root if path in ("", ".") else self._local(path)
        return sorted(os.listdir(local)) if local.is_dir() else []

    def checkpoint(self) -> None:
        """Files are on disk as soon as they are written."""


class ResourceFolder:
    """Files under ``prefix`` inside a data resource; a writable one commits a new dataset
    version at every checkpoint."""

    def __init__(self, resource: DataResource, prefix: str = "") -> None:
        self.resource = resource
        self.prefix = relative_path(prefix, "dataset path") if prefix else ""

    def _path(self, path: str) -> str:
        rel = relative_path(path)
        return f"{self.prefix}/{rel}" if self.prefix else rel

    def describe(self, path: str) -> str:
        inside = self.prefix if path in ("", ".") else self._path(path)
        return f"{self.resource.dataset}:{inside or '/'}"

    def read_bytes(self, path: str) -> bytes:
        full = self._path(path)
        if not self.resource.exists(full):
            raise LayoutError(f"{self.describe(path)}: file is missing")
        with self.resource.open(full, "rb") as f:
            return bytes(f.read())

    def write_bytes(self, path: str, data: bytes) -> None:
        with self.resource.open(self._path(path), "wb") as f:
            f.write(data)

    def exists(self, path: str) -> bool:
        return self.resource.exists(self._path(path))

    def listdir(self, path: str) -> list[str]:
        full = self._path(path) if path not in ("", ".") else (self.prefix or "/")
        if not self.resource.exists(full):
            return []
        return self.resource.listdir(full)

    def checkpoint(self) -> None:
        if self.resource.writable:
            self.resource.checkpoint()
