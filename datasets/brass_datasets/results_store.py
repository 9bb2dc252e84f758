"""The results dataset (``brass/benchmark_results``): one JSON file per stored result,
``results/<task>/<id>.json``, read and written through the registry's ``DatasetStore``.

Each submission commits a new version that adds one file; the store rebases concurrent
commits onto each other (distinct paths never conflict), so simultaneous submissions all
land.
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path
from typing import Any

from brass import NotFound
from brass._references import DatasetRef
from brass._resources import Change, ChangeKind

from .results import RESULTS_DATASET, StoredResult

RESULTS_FOLDER = "results"


class ResultsStore:
    def __init__(self, store: Any, dataset: str = RESULTS_DATASET) -> None:
        self.store = store                  # a brass_registry DatasetStore
        self.dataset = dataset
        self._parsed: dict[str, StoredResult] = {}   # by blob digest: blobs are immutable
        self._lock = threading.Lock()

    def _files(self) -> tuple[int | None, dict[str, Any]]:
        try:
            version = self.store.resolve(DatasetRef.parse(self.dataset))
        except NotFound:
            return None, {}
        return version.version, version.files

    def _read(self, path: str, entry: Any) -> StoredResult:
        with self._lock:
            cached = self._parsed.get(entry.blob)
        if cached is None:
            data = self.store.blobs.read(entry.blob, f"{self.dataset}: {path}")
            cached = StoredResult.model_validate_json(data)
            with self._lock:
                self._parsed[entry.blob] = cached
        return cached

    def tasks(self) -> list[str]:
        _, files = self._files()
        return sorted({p.split("/")[1] for p in files if p.startswith(RESULTS_FOLDER + "/")})

    def for_task(self, task: str) -> list[StoredResult]:
        """The task's results, oldest first."""
        _, files = self._files()
        prefix = f"{RESULTS_FOLDER}/{task}/"
        found = [self._read(p, e) for p, e in files.items() if p.startswith(prefix)]
        return sorted(found, key=lambda r: (r.submitted_at, r.id))

    def add(self, stored: StoredResult) -> int:
        """Commit ``stored`` as a new version of the results dataset; its number."""
        path = f"{RESULTS_FOLDER}/{stored.result.task}/{stored.id}.json"
        head, _ = self._files()
        with tempfile.TemporaryDirectory(prefix="brass-result-") as tmp:
            source = Path(tmp) / "result.json"
            source.write_text(stored.model_dump_json())
            version = self.store.commit(self.dataset, head, [Change(ChangeKind.WRITE, path,
                                                                    source)],
                                        message=f"{stored.result.task}: result {stored.id} "
                                        f"of {stored.result.submitter}",
                                        author=stored.submitted_by)
        return int(version.version)
