"""``brass cache ls|prune``: the dataset versions materialised on this host for its workers
(``brass_registry.cache``)."""

from __future__ import annotations

import argparse
import re
import time
from pathlib import Path
from typing import Any

from ._config import BrassHome
from ._dataset_transfer import human

_UNITS = {"s": 1, "m": 60, "h": 3600, "d": 86400}


def duration(text: str) -> float:
    """``30s``, ``15m``, ``12h``, ``7d`` (or plain seconds) in seconds."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([smhd]?)\s*", text)
    if not match:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a duration such as 30s, 15m, "
                                         "12h or 7d")
    return float(match[1]) * _UNITS[match[2] or "s"]


def add_parser(sub: Any) -> None:
    cache = sub.add_parser("cache", help="list or prune the dataset versions materialised "
                           "on this host for its workers")
    cache.add_argument("--dir", type=Path, default=None,
                       help="the cache folder (default: BRASS_HOME/cache/datasets)")
    verbs = cache.add_subparsers(dest="verb", required=True)
    verbs.add_parser("ls", help="cached versions, least recently used first")
    prune = verbs.add_parser("prune", help="remove versions no worker used for a while")
    prune.add_argument("--older-than", type=duration, default=duration("7d"),
                       metavar="AGE", help="unused for at least AGE (default 7d)")
    prune.add_argument("--dry-run", action="store_true", help="only say what would go")
    cache.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from brass_registry.cache import cached_trees, prune_cache

    folder = args.dir or BrassHome.from_env().cache / "datasets"
    if args.verb == "ls":
        now = time.time()
        for tree in cached_trees(folder):
            print(f"{tree.dataset:50s} {tree.files:>8d} files {human(tree.bytes):>9s} "
                  f"(own {human(tree.own_bytes):>9s})  used {(now - tree.last_used) / 3600:.1f}"
                  " h ago")
        return 0
    report = prune_cache(folder, args.older_than, dry_run=args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for tree in report.trees:
        print(f"{verb} {tree.dataset}")
    print(f"{verb} {len(report.trees)} version(s), {len(report.staging)} unfinished "
          f"build(s) and {report.blobs} downloaded blob(s): {human(report.freed_bytes)}")
    return 0
