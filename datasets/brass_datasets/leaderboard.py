"""Ranking stored results into a task's leaderboard (pure: no I/O).

``entries`` keeps the best result of each submitter (a service version, or a team for a
physical protocol) on each dataset version, ranked by the chosen metric in its direction;
``submissions`` is every result in the order it arrived, for the plot.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from .errors import BenchmarkError
from .protocol import Direction
from .results import MetricInfo, ProtocolResult, StoredResult


@dataclass(frozen=True)
class LeaderboardEntry:
    rank: int
    id: str
    kind: str
    submitter: str          # service@version, or the protocol's executor
    dataset: str            # ns/name@version, or protocol@version
    value: float
    metrics: dict[str, float]
    cases: int
    failed: int
    submitted_at: float


@dataclass(frozen=True)
class Leaderboard:
    task: str
    metric: str
    direction: Direction
    metrics: list[MetricInfo]
    entries: list[LeaderboardEntry]
    submissions: list[LeaderboardEntry]

    def to_json(self) -> dict[str, Any]:
        return {"task": self.task, "metric": self.metric, "direction": self.direction.value,
                "metrics": [m.model_dump(mode="json") for m in self.metrics],
                "entries": [asdict(e) for e in self.entries],
                "submissions": [asdict(e) for e in self.submissions]}


def _entry(stored: StoredResult, metric: str, rank: int = 0) -> LeaderboardEntry:
    result = stored.result
    if isinstance(result, ProtocolResult):
        dataset, cases, failed = f"{result.task}@{result.protocol_version}", result.trials, 0
    else:
        dataset = f"{result.dataset}@{result.dataset_version}"
        cases, failed = result.cases, result.failed
    return LeaderboardEntry(rank, stored.id, result.kind, result.submitter, dataset,
                            result.metrics[metric], dict(result.metrics), cases, failed,
                            stored.submitted_at)


def choose_metric(task: str, metrics: list[MetricInfo], metric: str | None) -> MetricInfo:
    """The named metric (default: the task's primary, listed first)."""
    names = [m.name for m in metrics]
    if metric is None:
        return metrics[0]
    if metric not in names:
        raise BenchmarkError(f"metric {metric!r} is not defined for task {task!r}; its "
                             f"metrics are {names}", metrics=names)
    return metrics[names.index(metric)]


def build_leaderboard(task: str, metrics: list[MetricInfo], results: list[StoredResult],
                      metric: str | None = None) -> Leaderboard:
    chosen = choose_metric(task, metrics, metric)
    having = [r for r in results if chosen.name in r.result.metrics]
    submissions = [_entry(r, chosen.name) for r in having]
    sign = -1.0 if chosen.direction is Direction.HIGHER_IS_BETTER else 1.0
    best: dict[tuple[str, str], LeaderboardEntry] = {}
    for entry in submissions:
        key = (entry.submitter, entry.dataset)
        if key not in best or sign * entry.value < sign * best[key].value:
            best[key] = entry
    ranked = sorted(best.values(), key=lambda e: (sign * e.value, e.submitted_at))
    entries = [replace(e, rank=i + 1) for i, e in enumerate(ranked)]
    return Leaderboard(task, chosen.name, chosen.direction, metrics, entries, submissions)
