"""The dataset store and materializer on the filesystem object store: content addressing,
versions, tags, diffs, the compare-and-swap head with change-set rebase (appends merge,
conflicting writes 409), corruption detection, read-only caches."""

from __future__ import annotations

import multiprocessing
import os
import stat
import time
from pathlib import Path

import pytest

from brass import Conflict, DatasetRef, InternalError, NotFound, ValidationError
from brass._resources import Change, ChangeKind
from brass_registry.blobs import FilesystemBlobStore, put_bytes
from brass_registry.datasets import FileEntry, FilesystemDatasetStore, diff_versions
from brass_registry.materialize import LocalMaterializer


def tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    root.mkdir(parents=True, exist_ok=True)
    return root


def text_of(store: FilesystemDatasetStore, ref: str, path: str) -> str:
    entry = store.resolve(DatasetRef.parse(ref)).files[path]
    return store.blob_path(entry.blob).read_text()


def append(tmp_path: Path, text: str) -> Path:
    source = tmp_path / f"extra-{time.monotonic_ns()}"
    source.write_text(text)
    return source


@pytest.fixture()
def store(tmp_path):
    return FilesystemDatasetStore(tmp_path / "store")


def test_push_creates_versions_and_stores_identical_files_once(store, tmp_path):
    first = store.push_directory(tree(tmp_path / "a", {"x.txt": "same", "d/y.txt": "same"}),
                                 "lab/objects", message="first", author="alice")
    assert first.version == 1 and set(first.files) == {"x.txt", "d/y.txt"}
    assert first.files["x.txt"].blob == first.files["d/y.txt"].blob
    assert isinstance(store.blobs, FilesystemBlobStore)
    assert list(store.blobs.digests()) == [first.files["x.txt"].blob]
    second = store.push_directory(tree(tmp_path / "b", {"x.txt": "changed"}), "lab/objects")
    assert second.version == 2 and set(second.files) == {"x.txt"} and second.parent == 1
    assert store.resolve(DatasetRef.parse("lab/objects")).version == 2
    assert store.resolve(DatasetRef.parse("lab/objects@1")).files == first.files
    assert store.versions("lab/objects") == [1, 2]
    assert [v.version for v in store.history("lab/objects")] == [2, 1]
    assert (first.message, first.author, first.size) == ("first", "alice", 8)
    assert store.list_datasets() == ["lab/objects"]


def test_unknown_dataset_version_and_tag_are_404_naming_them(store, tmp_path):
    store.push_directory(tree(tmp_path / "a", {"x": "1"}), "lab/objects")
    with pytest.raises(NotFound, match=r"lab/other does not exist; datasets: \['lab/objects'"):
        store.resolve(DatasetRef.parse("lab/other"))
    with pytest.raises(NotFound, match="no version 7; its versions are 1 to 1"):
        store.resolve(DatasetRef.parse("lab/objects@7"))
    with pytest.raises(NotFound, match="no tag 'golden'"):
        store.resolve(DatasetRef.parse("lab/objects@golden"))


def test_tags_name_versions_and_move_only_when_forced(store, tmp_path):
    for text in ("1", "2"):
        store.push_directory(tree(tmp_path / text, {"x": text}), "lab/t")
    store.tag("lab/t", "golden", 1)
    assert store.resolve(DatasetRef.parse("lab/t@golden")).version == 1
    store.tag("lab/t", "golden", 1)  # the same again is fine
    with pytest.raises(Conflict, match="already names version 1"):
        store.tag("lab/t", "golden", 2)
    store.tag("lab/t", "golden", 2, force=True)
    assert store.tags("lab/t") == {"golden": 2}
    with pytest.raises(ValidationError, match="numbers and 'latest'"):
        store.tag("lab/t", "latest", 1)
    with pytest.raises(NotFound, match="no version 9"):
        store.tag("lab/t", "future", 9)


def test_diff_lists_added_removed_and_changed_paths(store, tmp_path):
    old = store.push_directory(tree(tmp_path / "a", {"keep": "k", "gone": "g", "edit": "1"}),
                               "lab/d")
    new = store.push_directory(tree(tmp_path / "b", {"keep": "k", "new": "n", "edit": "22"}),
                               "lab/d")
    diff = diff_versions(old, new)
    assert (diff.added, diff.removed, diff.changed) == (["new"], ["gone"], ["edit"])
    assert diff.to_json()["changed"] == {"edit": [1, 2]}


def test_appends_merge_and_conflicting_writes_fail(store, tmp_path):
    base = store.push_directory(tree(tmp_path / "a", {"log.txt": "0\n", "cfg": "a"}), "lab/log")
    store.commit("lab/log", base.version, [Change(ChangeKind.APPEND, "log.txt",
                                                  append(tmp_path, "1\n"))])
    merged = store.commit("lab/log", base.version, [Change(ChangeKind.APPEND, "log.txt",
                                                           append(tmp_path, "2\n"))])
    # the second writer's base was stale: its append still lands
    assert text_of(store, "lab/log", "log.txt") == "0\n1\n2\n"
    store.commit("lab/log", merged.version, [Change(ChangeKind.WRITE, "cfg",
                                                    append(tmp_path, "b"))])
    with pytest.raises(Conflict, match="'cfg' was changed by another writer"):
        store.commit("lab/log", merged.version, [Change(ChangeKind.WRITE, "cfg",
                                                        append(tmp_path, "c"))])
    assert store.versions("lab/log") == [1, 2, 3, 4]  # the conflict committed nothing


def test_a_head_that_moves_during_a_commit_is_rebased(tmp_path):
    """Another writer commits between this commit reading the head and swapping it: the
    swap fails, the change-set is rebased onto the new head, and both appends land."""
    root = tmp_path / "store"
    other = FilesystemDatasetStore(root)
    base = other.push_directory(tree(tmp_path / "a", {"log": "0\n"}), "lab/race")
    raced = []

    def competing_commit() -> None:
        if not raced:
            raced.append(other.commit("lab/race", base.version, [
                Change(ChangeKind.APPEND, "log", append(tmp_path, "other\n"))]))

    store = FilesystemDatasetStore(root, before_swap=competing_commit)
    mine = store.commit("lab/race", base.version, [Change(ChangeKind.APPEND, "log",
                                                          append(tmp_path, "mine\n"))])
    assert (raced[0].version, mine.version, mine.parent, mine.rebased) == (2, 3, 2, 1)
    assert text_of(store, "lab/race", "log") == "0\nother\nmine\n"


def test_a_write_conflict_found_on_retry_commits_nothing(tmp_path):
    root = tmp_path / "store"
    other = FilesystemDatasetStore(root)
    base = other.push_directory(tree(tmp_path / "a", {"cfg": "a"}), "lab/cfg")

    def competing_write() -> None:
        if other.head("lab/cfg") == 1:
            other.commit("lab/cfg", 1, [Change(ChangeKind.WRITE, "cfg", append(tmp_path, "b"))])

    store = FilesystemDatasetStore(root, before_swap=competing_write)
    with pytest.raises(Conflict, match="'cfg' was changed by another writer"):
        store.commit("lab/cfg", base.version, [Change(ChangeKind.WRITE, "cfg",
                                                      append(tmp_path, "c"))])
    assert store.versions("lab/cfg") == [1, 2] and text_of(store, "lab/cfg", "cfg") == "b"


def _writer(root: str, writer: int, records: int, delay_s: float) -> int:
    """One writer process: append ``records`` lines, each against the head it read first,
    sleeping between reading the head and swapping it. Returns how often it was rebased."""
    store = FilesystemDatasetStore(root, before_swap=lambda: time.sleep(delay_s))
    scratch = Path(root) / f"scratch-{writer}"
    scratch.mkdir()
    rebased = 0
    for record in range(records):
        source = scratch / str(record)
        source.write_text(f"writer {writer} record {record}\n")
        base = store.head("lab/shared")
        version = store.commit("lab/shared", base, [Change(ChangeKind.APPEND, "log.txt",
                                                           source)])
        rebased += version.rebased
    return rebased


@pytest.mark.slow
def test_eight_writer_processes_lose_no_append(tmp_path):
    root = tmp_path / "store"
    store = FilesystemDatasetStore(root)
    store.push_directory(tree(tmp_path / "a", {"log.txt": ""}), "lab/shared")
    with multiprocessing.get_context("spawn").Pool(8) as pool:
        rebased = pool.starmap(_writer, [(str(root), w, 100, 0.002) for w in range(8)])
    lines = text_of(store, "lab/shared", "log.txt").splitlines()
    assert len(lines) == 800
    for w in range(8):  # every record of every writer, each once, in its writer's order
        assert [line for line in lines if line.startswith(f"writer {w} ")] == [
            f"writer {w} record {r}" for r in range(100)]
    assert store.versions("lab/shared") == list(range(1, 802))
    assert sum(rebased) > 0  # conflicts happened, and were resolved by rebasing
    assert sum(v.rebased for v in store.history("lab/shared", 801)) == sum(rebased)


def test_create_version_needs_stored_blobs_and_clean_paths(store):
    blob = put_bytes(store.blobs, b"content")
    entry = FileEntry(blob.digest, blob.size)
    made = store.create_version("lab/up", {"a/b.txt": entry}, public=False)
    assert made.version == 1 and not store.is_public("lab/up")
    absent = FileEntry("0" * 64, 3)
    with pytest.raises(ValidationError, match="1 blob.s. are not in the object store"):
        store.create_version("lab/up", {"x": absent})
    with pytest.raises(ValidationError, match="differ from their blobs"):
        store.create_version("lab/up", {"x": FileEntry(blob.digest, 99)})
    for bad, why in (("../escape", "leaves the dataset root"), ("/etc/passwd", "absolute"),
                     ("a/./b", "not normalized"), ("a//b", "not normalized"),
                     ("", "relative POSIX path")):
        with pytest.raises(ValidationError, match=why):
            store.create_version("lab/up", {bad: entry})
    assert store.versions("lab/up") == [1]


def test_datasets_are_public_unless_made_private(store, tmp_path):
    store.push_directory(tree(tmp_path / "a", {"x": "1"}), "lab/open")
    assert store.is_public("lab/open") and store.info("lab/open").public
    store.set_public("lab/open", False)
    assert not store.info("lab/open").public


def test_materialized_files_are_read_only_hard_links_built_once(store, tmp_path):
    version = store.push_directory(tree(tmp_path / "a", {"objects/mug.txt": "mug"}), "lab/m")
    materializer = LocalMaterializer(store.blobs, tmp_path / "cache")
    root = materializer.materialize(version)
    assert (root / "objects" / "mug.txt").read_text() == "mug"
    mode = os.stat(root / "objects" / "mug.txt").st_mode
    assert not mode & (stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH)
    assert os.stat(root / "objects" / "mug.txt").st_ino == os.stat(
        store.blob_path(version.files["objects/mug.txt"].blob)).st_ino  # a hard link
    marker = root.parent / ".brass-complete"
    built = marker.stat().st_ino  # a rebuild makes a new marker file
    again = LocalMaterializer(store.blobs, tmp_path / "cache")  # another worker on the host
    assert again.materialize(version) == root and marker.stat().st_ino == built


def test_corrupt_blob_is_detected_and_not_served(store, tmp_path):
    version = store.push_directory(tree(tmp_path / "a", {"x.txt": "good"}), "lab/c")
    blob = store.blob_path(version.files["x.txt"].blob)
    os.chmod(blob, 0o644)
    blob.write_text("evil")
    with pytest.raises(InternalError, match=r"file 'x.txt' of lab/c@1: blob [\w-]+ is corrupt"):
        LocalMaterializer(store.blobs, tmp_path / "cache").materialize(version)
    with pytest.raises(InternalError, match="corrupt"):
        store.blobs.read(version.files["x.txt"].blob, "x.txt")
    assert not (tmp_path / "cache" / "trees" / "lab" / "c" / "1").exists()


def test_a_blob_corrupted_after_it_was_verified_is_caught(store, tmp_path):
    first = store.push_directory(tree(tmp_path / "a", {"x.txt": "good"}), "lab/later")
    materializer = LocalMaterializer(store.blobs, tmp_path / "cache")
    materializer.materialize(first)
    blob = store.blob_path(first.files["x.txt"].blob)
    os.chmod(blob, 0o644)
    blob.write_text("bad!")  # same size, new mtime
    second = store.create_version("lab/later", dict(first.files))
    with pytest.raises(InternalError, match="corrupt"):
        materializer.materialize(second)


def test_push_follows_symlinks_inside_the_tree_and_rejects_ones_leaving_it(store, tmp_path):
    root = tree(tmp_path / "a", {"real/x": "1"})
    (root / "alias").symlink_to(root / "real")
    version = store.push_directory(root, "lab/s")
    assert set(version.files) == {"real/x", "alias/x"}
    (tmp_path / "secret").write_text("s")
    (root / "link").symlink_to(tmp_path / "secret")
    with pytest.raises(ValidationError, match="symlink that leaves"):
        store.push_directory(root, "lab/s")
    assert store.versions("lab/s") == [1]


def test_push_stops_at_a_symlink_loop(store, tmp_path):
    root = tree(tmp_path / "a", {"d/x": "1"})
    (root / "d" / "up").symlink_to(root)
    assert set(store.push_directory(root, "lab/loop").files) == {"d/x"}  # no endless walk
