"""The resumable log of one benchmark run: one JSON line per finished case.

A run is identified by what it measures (service version, method, dataset version); a run
that is interrupted and started again skips the cases already in its journal.
"""

from __future__ import annotations

import hashlib
import threading
from pathlib import Path

import pydantic

from .results import CaseOutcome


def run_key(service: str, service_version: str, method: str, dataset: str,
            dataset_version: int) -> str:
    text = f"{service}@{service_version}/{method} on {dataset}@{dataset_version}"
    return hashlib.sha256(text.encode()).hexdigest()[:24]


class RunJournal:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()

    def load(self) -> dict[str, CaseOutcome]:
        """The outcomes recorded so far; a line cut off by an interruption is ignored."""
        out: dict[str, CaseOutcome] = {}
        if not self.path.exists():
            return out
        for line in self.path.read_text().splitlines():
            try:
                outcome = CaseOutcome.model_validate_json(line)
            except pydantic.ValidationError:
                continue
            out[outcome.case] = outcome
        return out

    def append(self, outcome: CaseOutcome) -> None:
        line = outcome.model_dump_json() + "\n"
        with self._lock:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a") as f:
                f.write(line)

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)
