"""The worker hosts' dataset cache (``materialize.py``): what it holds, and pruning what
no worker has used for a while.

The cache keeps one tree per dataset version (``trees/<ns>/<name>/<version>/``, hard links
to the object store's blobs, or to blobs downloaded into ``blobs/`` when the store is
elsewhere). A tree's last use is the time of its ``.brass-complete`` marker, which the
materializer refreshes (at most hourly) whenever a call attaches the version, so a version
that a running worker keeps using is never old. Pruning removes trees unused for longer
than a threshold, staging folders that a crashed build left behind, and downloaded blobs
that no remaining tree links.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .materialize import COMPLETE

STAGING_GRACE_S = 3600.0    # a build in progress is younger than this


@dataclass(frozen=True)
class CachedTree:
    dataset: str                # ns/name@version
    path: Path
    last_used: float            # epoch seconds
    files: int
    bytes: int                  # apparent size of its files
    own_bytes: int              # bytes only this tree holds (files with no other link)


@dataclass
class PruneReport:
    trees: list[CachedTree] = field(default_factory=list)
    staging: list[Path] = field(default_factory=list)
    blobs: int = 0
    freed_bytes: int = 0


def _walk_files(root: Path) -> Iterator[os.stat_result]:
    for folder, _, names in os.walk(root):
        for name in names:
            try:
                yield os.lstat(os.path.join(folder, name))
            except FileNotFoundError:
                continue


def cached_trees(cache: Path) -> list[CachedTree]:
    """The complete trees of ``cache``, least recently used first."""
    found = []
    for marker in Path(cache).glob(f"trees/*/*/*/{COMPLETE}"):
        tree = marker.parent
        ns, name, version = tree.parts[-3:]
        stats = list(_walk_files(tree / "files"))
        found.append(CachedTree(f"{ns}/{name}@{version}", tree, marker.stat().st_mtime,
                                len(stats), sum(s.st_size for s in stats),
                                sum(s.st_size for s in stats if s.st_nlink == 1)))
    return sorted(found, key=lambda t: t.last_used)


def prune_cache(cache: Path, older_than_s: float, dry_run: bool = False,
                now: float | None = None) -> PruneReport:
    """Remove the trees of ``cache`` unused for ``older_than_s`` seconds, leftover staging
    folders, then downloaded blobs no tree links; with ``dry_run``, only say what would
    go."""
    if older_than_s < 0:
        raise ValueError(f"older_than_s must be ≥ 0, got {older_than_s}")
    now = time.time() if now is None else now
    cache = Path(cache)
    report = PruneReport()
    for tree in cached_trees(cache):
        if now - tree.last_used < older_than_s:
            continue
        report.trees.append(tree)
        report.freed_bytes += tree.own_bytes
        if not dry_run:
            # the marker first: a tree without it is incomplete, and never attached again
            (tree.path / COMPLETE).unlink(missing_ok=True)
            shutil.rmtree(tree.path, ignore_errors=True)
    for staging in cache.glob("trees/*/*/.staging-*"):
        if now - staging.stat().st_mtime >= STAGING_GRACE_S:
            report.staging.append(staging)
            if not dry_run:
                shutil.rmtree(staging, ignore_errors=True)
    # In a dry run the pruned trees still link their blobs: count those links instead.
    pruned_links = Counter(st.st_ino for tree in report.trees
                           for st in _walk_files(tree.path / "files")) if dry_run else Counter()
    for blob in cache.glob("blobs/*/*"):
        st = blob.stat()
        if st.st_nlink - pruned_links[st.st_ino] == 1 and now - st.st_mtime >= older_than_s:
            report.blobs += 1
            report.freed_bytes += st.st_size
            if not dry_run:
                blob.unlink(missing_ok=True)
    return report
