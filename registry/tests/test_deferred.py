"""Deferred bundled datasets: made and registered after the platform serves, listed as
pending until then (and named so in the store's not-found errors), stopped with it."""

from __future__ import annotations

import asyncio
import os
import signal
from pathlib import Path

import pytest

import brass_datasets.bundled as bundled_module
from brass import NotFound
from brass._config import BrassHome
from brass._references import DatasetRef
from brass_datasets.bundled import BundledDataset
from brass_registry import deferred
from brass_registry.dataset_access import DatasetAccess, NamespaceOwners
from brass_registry.datasets import FilesystemDatasetStore
from brass_registry.identity import Action, Identity
from conftest import wait_for


def _fake_bundled(seen_pending: list[list[str]], home: Path) -> list[BundledDataset]:
    def writer(text: str):  # type: ignore[no-untyped-def]
        def write(root: Path) -> None:
            seen_pending.append(deferred.pending(home))
            (root / "data.txt").write_text(text)
        return write

    return [BundledDataset("brass/quick", writer("quick")),
            BundledDataset("brass/slow_a", writer("a"), deferred=True),
            BundledDataset("brass/slow_b", writer("b"), deferred=True)]


def test_prepare_registers_the_deferred_ones_in_order_then_nothing_twice(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[list[str]] = []
    monkeypatch.setattr(bundled_module, "bundled_datasets", lambda: _fake_bundled(seen, tmp_path))
    assert deferred.prepare(tmp_path) == ["brass/slow_a", "brass/slow_b"]
    assert seen == [["brass/slow_a", "brass/slow_b"], ["brass/slow_b"]]
    assert deferred.pending(tmp_path) == [] and not deferred.pending_file(tmp_path).exists()
    store = FilesystemDatasetStore(tmp_path / "datasets")
    assert store.list_datasets() == ["brass/slow_a", "brass/slow_b"]  # not the quick one
    assert deferred.prepare(tmp_path) == []  # unchanged files: no new versions
    assert store.head("brass/slow_a") == 1


def test_a_fingerprinted_dataset_is_made_once(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    made: list[str] = []
    source = {"print": "v1"}

    def write(root: Path) -> None:
        made.append(source["print"])
        (root / "data.txt").write_text("same files")

    monkeypatch.setattr(bundled_module, "bundled_datasets", lambda: [BundledDataset(
        "brass/trained", write, deferred=True, fingerprint=lambda: source["print"])])
    assert deferred.prepare(tmp_path) == ["brass/trained"]
    assert deferred.prepare(tmp_path) == [] and made == ["v1"]  # not made again
    source["print"] = "v2"
    assert deferred.prepare(tmp_path) == ["brass/trained"] and made == ["v1", "v2"]
    store = FilesystemDatasetStore(tmp_path / "datasets")
    assert store.resolve(DatasetRef.parse("brass/trained")).message.endswith("(made from v2)")


def test_a_failed_preparation_leaves_nothing_pending(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(root: Path) -> None:
        raise RuntimeError("renderer broke")

    monkeypatch.setattr(bundled_module, "bundled_datasets",
                        lambda: [BundledDataset("brass/broken", broken, deferred=True)])
    with pytest.raises(RuntimeError, match="renderer broke"):
        deferred.prepare(tmp_path)
    assert deferred.pending(tmp_path) == []


def test_a_pending_dataset_is_named_as_being_prepared(tmp_path: Path) -> None:
    store = FilesystemDatasetStore(tmp_path / "datasets")
    deferred._write_pending(tmp_path, ["brass/slow_a"])
    with pytest.raises(NotFound, match="brass/slow_a is still being prepared by brass up"):
        store.resolve(DatasetRef.parse("brass/slow_a"))
    with pytest.raises(NotFound, match="brass/other does not exist"):
        store.resolve(DatasetRef.parse("brass/other"))
    # the gateway's 404, as a caller who may see it gets it
    access = DatasetAccess(store, NamespaceOwners(None))  # an admin needs no owner lookup
    admin = Identity("local-admin", frozenset({Action.ADMIN.value}))
    found = asyncio.run(access.unknown(admin, "brass/slow_a"))
    assert "still being prepared" in str(found)


def test_the_background_process_stops_with_the_platform(tmp_path: Path) -> None:
    home = BrassHome(tmp_path)
    preparation = deferred.DeferredPreparation(home)
    preparation.start()
    process = preparation.process
    assert process is not None
    assert "brass/instance_recognition_ycb_models" in deferred.pending(tmp_path)
    wait_for(lambda: os.getpriority(os.PRIO_PROCESS, process.pid) >= deferred.NICENESS, 30,
             what="the preparation to lower its priority")
    preparation.stop()
    assert process.returncode in (-signal.SIGTERM, 143, -signal.SIGKILL)
    assert deferred.pending(tmp_path) == []
    assert preparation.log_path.is_file()
