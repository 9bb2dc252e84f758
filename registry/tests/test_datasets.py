"""The filesystem dataset store and materializer: content addressing, versions, change-set
rebase (appends merge, conflicting writes 409), corruption detection, read-only caches."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from brass import Conflict, DatasetRef, InternalError, NotFound, ValidationError
from brass._resources import Change, ChangeKind
from brass_registry.datasets import FilesystemDatasetStore, LocalMaterializer


def tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


@pytest.fixture()
def store(tmp_path):
    return FilesystemDatasetStore(tmp_path / "store")


def test_push_creates_versions_and_stores_identical_files_once(store, tmp_path):
    first = store.push_directory(tree(tmp_path / "a", {"x.txt": "same", "d/y.txt": "same"}),
                                 "lab/objects")
    assert first.version == 1 and set(first.files) == {"x.txt", "d/y.txt"}
    assert first.files["x.txt"].blob == first.files["d/y.txt"].blob
    assert len(list((store.root / "blobs").rglob("*"))) == 2  # one folder, one blob
    second = store.push_directory(tree(tmp_path / "b", {"x.txt": "changed"}), "lab/objects")
    assert second.version == 2 and set(second.files) == {"x.txt"}
    assert store.resolve(DatasetRef.parse("lab/objects")).version == 2
    assert store.resolve(DatasetRef.parse("lab/objects@1")).files == first.files
    assert store.versions("lab/objects") == [1, 2]


def test_unknown_dataset_and_version_are_404(store, tmp_path):
    store.push_directory(tree(tmp_path / "a", {"x": "1"}), "lab/objects")
    with pytest.raises(NotFound, match="lab/other does not exist"):
        store.resolve(DatasetRef.parse("lab/other"))
    with pytest.raises(NotFound, match="no version 7"):
        store.resolve(DatasetRef.parse("lab/objects@7"))


def test_appends_merge_and_conflicting_writes_fail(store, tmp_path):
    base = store.push_directory(tree(tmp_path / "a", {"log.txt": "0\n", "cfg": "a"}), "lab/log")
    (tmp_path / "one").write_text("1\n")
    (tmp_path / "two").write_text("2\n")
    store.commit("lab/log", base.version, [Change(ChangeKind.APPEND, "log.txt",
                                                  tmp_path / "one")])
    merged = store.commit("lab/log", base.version, [Change(ChangeKind.APPEND, "log.txt",
                                                           tmp_path / "two")])
    text = store.blob_path(merged.files["log.txt"].blob).read_text()
    assert text == "0\n1\n2\n"  # the second writer's base was stale: its append still lands
    store.commit("lab/log", merged.version, [Change(ChangeKind.WRITE, "cfg", tmp_path / "one")])
    with pytest.raises(Conflict, match="'cfg' was changed by another writer"):
        store.commit("lab/log", merged.version, [Change(ChangeKind.WRITE, "cfg",
                                                        tmp_path / "two")])
    assert store.versions("lab/log") == [1, 2, 3, 4]  # the conflict committed nothing


def test_materialized_files_are_read_only_and_shared(store, tmp_path):
    version = store.push_directory(tree(tmp_path / "a", {"objects/mug.txt": "mug"}), "lab/m")
    materializer = LocalMaterializer(store, tmp_path / "cache")
    root = materializer.materialize(version)
    assert (root / "objects" / "mug.txt").read_text() == "mug"
    mode = os.stat(root / "objects" / "mug.txt").st_mode
    assert not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
    assert os.stat(root / "objects" / "mug.txt").st_ino == os.stat(
        store.blob_path(version.files["objects/mug.txt"].blob)).st_ino  # a hard link
    assert materializer.materialize(version) == root


def test_corrupt_blob_is_detected_and_not_served(store, tmp_path):
    version = store.push_directory(tree(tmp_path / "a", {"x.txt": "good"}), "lab/c")
    blob = store.blob_path(version.files["x.txt"].blob)
    os.chmod(blob, 0o644)
    blob.write_text("evil")
    with pytest.raises(InternalError, match="corrupt"):
        LocalMaterializer(store, tmp_path / "cache").materialize(version)


def test_push_rejects_symlinks_leaving_the_tree(store, tmp_path):
    root = tree(tmp_path / "a", {"x": "1"})
    (tmp_path / "secret").write_text("s")
    (root / "link").symlink_to(tmp_path / "secret")
    with pytest.raises(ValidationError, match="symlink"):
        store.push_directory(root, "lab/s")
