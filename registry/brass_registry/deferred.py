"""The bundled datasets that take minutes to make the first time (``BundledDataset.deferred``:
the recognition benchmark's model library and scenes), registered after ``brass up``
serves, by a background process of lower priority: ``python -m brass_registry.deferred``.

The process writes what it is doing to ``<home>/logs/bundled.log`` and keeps
``<home>/bundled_pending`` listing the datasets it has still to register (the gateway names
them in its 404s); ``brass up`` stops it on shutdown.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from brass._config import BrassHome

log = logging.getLogger("brass.bundled")

PENDING_FILE = "bundled_pending"
LOG_FILE = "bundled.log"
NICENESS = 10


def pending_file(home: Path) -> Path:
    return Path(home) / PENDING_FILE


def pending(home: Path) -> list[str]:
    """The deferred bundled datasets still being prepared for the platform at ``home``."""
    try:
        return pending_file(home).read_text().split()
    except FileNotFoundError:
        return []


def _write_pending(home: Path, names: Sequence[str]) -> None:
    path = pending_file(home)
    if not names:
        path.unlink(missing_ok=True)
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(f"{n}\n" for n in names))
    os.replace(tmp, path)


def deferred_names() -> list[str]:
    """The deferred bundled datasets of the installed packages, in the order they are made."""
    from brass_datasets.bundled import bundled_datasets

    return [b.dataset for b in bundled_datasets() if b.deferred]


def prepare(home: Path) -> list[str]:
    """Make and register every deferred bundled dataset; the ones that got a new version."""
    from brass_datasets.bundled import register_bundled_benchmarks

    from .datasets import open_dataset_store

    left = deferred_names()
    _write_pending(home, left)
    started = time.monotonic()

    def done(name: str) -> None:
        left.remove(name)
        _write_pending(home, left)
        log.info("ready: %s (%.0f s)", name, time.monotonic() - started)
        if left:
            log.info("making %s", left[0])

    if left:
        log.info("making %s", left[0])

    try:
        return register_bundled_benchmarks(open_dataset_store(home / "datasets"), deferred=True,
                                           on_ready=done)
    finally:
        _write_pending(home, [])


class DeferredPreparation:
    """The background process, started by ``brass up``."""

    def __init__(self, home: BrassHome) -> None:
        self.home = home
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def log_path(self) -> Path:
        return self.home.logs / LOG_FILE

    def start(self) -> list[str]:
        """Start making the deferred datasets; which they are."""
        names = deferred_names()
        if not names:
            return []
        _write_pending(self.home.root, names)  # before the gateway can be asked for them
        self.home.logs.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "ab") as out:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "brass_registry.deferred", "--home",
                 str(self.home.root)], stdout=out, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL)
        return names

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.process is None:
            return
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.process = None
        _write_pending(self.home.root, [])


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m brass_registry.deferred",
        description="Make and register the bundled datasets that take minutes to make (the "
                    "recognition benchmark), into the platform at --home; brass up runs this "
                    "in the background.")
    parser.add_argument("--home", type=Path, default=None,
                        help="the platform's BRASS_HOME (default: BRASS_HOME or ~/.brass)")
    args = parser.parse_args(argv)
    os.nice(NICENESS)  # the platform's own work comes first
    # Stopped by brass up: unwind, so that half-made folders are removed.
    stopped: list[int] = []

    def stop(signum: int, _: Any) -> None:
        stopped.append(signum)
        sys.exit(143)

    signal.signal(signal.SIGTERM, stop)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    home = (args.home or BrassHome.from_env().root).resolve()
    os.environ["BRASS_HOME"] = str(home)  # the cache of what was made is the home's
    try:
        pushed = prepare(home)
    except BaseException as exc:
        if stopped:  # the exit may surface as another error (a panic in an extension import)
            return 143
        if not isinstance(exc, Exception):
            raise
        log.exception("preparing the bundled datasets failed")
        return 1
    log.info("all bundled datasets ready; new versions: %s", ", ".join(pushed) or "none")
    return 0


if __name__ == "__main__":
    sys.exit(main())
