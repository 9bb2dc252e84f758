"""The worker hosts' dataset cache: listing it, pruning versions no call attached for a
while (and nothing that is in use), unfinished builds and downloaded blobs nobody links."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from brass._cli import main
from brass_registry.blobs import FilesystemBlobStore
from brass_registry.cache import STAGING_GRACE_S, cached_trees, prune_cache
from brass_registry.datasets import FilesystemDatasetStore
from brass_registry.materialize import COMPLETE, LocalMaterializer

DAY = 86400.0


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


class RemoteBlobs(FilesystemBlobStore):
    """The object store on another disk (as S3 is): no local paths, so the materializer
    downloads each blob into its own blob cache."""

    def local_path(self, digest: str) -> Path | None:
        return None


def _age(tree: Path, seconds: float) -> None:
    past = time.time() - seconds
    os.utime(tree / COMPLETE, (past, past))


def test_prune_removes_only_versions_unused_for_long(tmp_path: Path) -> None:
    store = FilesystemDatasetStore(tmp_path / "datasets")
    old = store.push_directory(_tree(tmp_path / "a", {"x.txt": "old"}), "lab/old")
    new = store.push_directory(_tree(tmp_path / "b", {"y.txt": "new"}), "lab/new")
    cache = tmp_path / "cache"
    materializer = LocalMaterializer(store.blobs, cache)
    old_root, new_root = materializer.materialize(old), materializer.materialize(new)
    _age(old_root.parent, 8 * DAY)
    assert [t.dataset for t in cached_trees(cache)] == ["lab/old@1", "lab/new@1"]
    assert all(t.own_bytes == 0 for t in cached_trees(cache))  # hard links: nothing own
    dry = prune_cache(cache, 7 * DAY, dry_run=True)
    assert [t.dataset for t in dry.trees] == ["lab/old@1"] and old_root.exists()
    done = prune_cache(cache, 7 * DAY)
    assert [t.dataset for t in done.trees] == ["lab/old@1"]
    assert not old_root.exists() and (new_root / "y.txt").read_text() == "new"
    assert store.blobs.local_path(old.files["x.txt"].blob) is not None  # the store keeps it
    # a pruned version is simply built again when a call attaches it
    assert (LocalMaterializer(store.blobs, cache).materialize(old) / "x.txt").read_text() \
        == "old"


def test_attaching_a_version_keeps_it_fresh(tmp_path: Path) -> None:
    store = FilesystemDatasetStore(tmp_path / "datasets")
    version = store.push_directory(_tree(tmp_path / "a", {"x.txt": "1"}), "lab/busy")
    cache = tmp_path / "cache"
    root = LocalMaterializer(store.blobs, cache).materialize(version)
    _age(root.parent, 30 * DAY)
    LocalMaterializer(store.blobs, cache).materialize(version)  # a worker attaches it
    assert prune_cache(cache, 7 * DAY).trees == [] and root.exists()


def test_downloaded_blobs_go_with_the_last_tree_that_links_them(tmp_path: Path) -> None:
    remote = RemoteBlobs(tmp_path / "remote")
    store = FilesystemDatasetStore(tmp_path / "datasets", blobs=remote)
    shared = {"shared.bin": "s" * 1000}
    first = store.push_directory(_tree(tmp_path / "a", {**shared, "a.txt": "a" * 10}),
                                 "lab/first")
    second = store.push_directory(_tree(tmp_path / "b", shared), "lab/second")
    cache = tmp_path / "cache"
    materializer = LocalMaterializer(remote, cache)
    first_root = materializer.materialize(first)
    materializer.materialize(second)
    assert len(list((cache / "blobs").glob("*/*"))) == 2
    for blob in (cache / "blobs").glob("*/*"):
        past = time.time() - 8 * DAY
        os.utime(blob, (past, past))
    _age(first_root.parent, 8 * DAY)
    dry = prune_cache(cache, 7 * DAY, dry_run=True)
    assert dry.blobs == 1 and dry.freed_bytes == 10      # a.txt's blob; shared.bin stays
    done = prune_cache(cache, 7 * DAY)
    assert done.blobs == 1 and done.freed_bytes == 10
    remaining = list((cache / "blobs").glob("*/*"))
    assert [p.name for p in remaining] == [second.files["shared.bin"].blob]


def test_unfinished_builds_are_removed_once_stale(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    staging = cache / "trees" / "lab" / "x" / ".staging-abc"
    (staging / "files").mkdir(parents=True)
    assert prune_cache(cache, 0).staging == []          # maybe a build in progress
    past = time.time() - STAGING_GRACE_S - 60
    os.utime(staging, (past, past))
    assert prune_cache(cache, 7 * DAY).staging == [staging] and not staging.exists()
    with pytest.raises(ValueError, match="older_than_s must be ≥ 0"):
        prune_cache(cache, -1)


def test_the_cache_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = FilesystemDatasetStore(tmp_path / "datasets")
    version = store.push_directory(_tree(tmp_path / "a", {"x.txt": "1"}), "lab/cli")
    cache = tmp_path / "cache"
    _age(LocalMaterializer(store.blobs, cache).materialize(version).parent, 2 * DAY)
    assert main(["cache", "--dir", str(cache), "ls"]) == 0
    assert "lab/cli@1" in capsys.readouterr().out
    assert main(["cache", "--dir", str(cache), "prune", "--older-than", "3d"]) == 0
    assert "removed 0 version(s)" in capsys.readouterr().out
    assert main(["cache", "--dir", str(cache), "prune", "--older-than", "1d"]) == 0
    assert "removed lab/cli@1" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["cache", "prune", "--older-than", "soon"])
    assert "expected a duration such as 30s" in capsys.readouterr().err
