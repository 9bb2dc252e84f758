"""Scoring a case against its truth, and a metric over all cases (``BenchmarkSpec``).

A case that failed scores each metric's ``failure_value`` and stays in the mean; for the
pooled set metrics it answered nothing, so its truths still count against the recall.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from .benchmark import MetricKind, MetricSpec, ValueOf
from .errors import BenchmarkError

if TYPE_CHECKING:
    from .results import CaseOutcome


def _measured(metric: MetricSpec, outputs: dict[str, Any]) -> Any:
    if metric.output not in outputs:
        raise BenchmarkError(f"metric {metric.name!r}: the method has no output "
                             f"{metric.output!r}; it returned {sorted(outputs)}")
    value = outputs[metric.output]
    if metric.of is ValueOf.POINT_COUNT:
        xyz = getattr(value, "xyz", None)
        if xyz is None:
            raise BenchmarkError(f"metric {metric.name!r}: output {metric.output!r} is not "
                                 "a PointCloud")
        return int(np.isfinite(np.asarray(xyz)).all(axis=-1).sum())
    if metric.of is ValueOf.LENGTH:
        return len(value)
    if metric.of is ValueOf.FIRST:
        value = value[0] if len(value) else None
    return value.tolist() if isinstance(value, np.ndarray) else value


def _items(value: Any, what: str, metric: MetricSpec) -> list[Any]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple):
        raise BenchmarkError(f"metric {metric.name!r}: {what} is {type(value).__name__}, not "
                             "a list")
    return [v.tolist() if isinstance(v, np.ndarray) else v for v in value]


def case_counts(metric: MetricSpec, outputs: dict[str, Any] | None,
                truth: dict[str, Any]) -> list[int]:
    """A set metric's ``[matched, answered, expected]`` for one case, comparing the output
    list with the truth list as multisets (a label found twice in a scene that has it once
    matches once); ``outputs`` None is a failed case, which answered nothing."""
    if metric.truth not in truth:
        raise BenchmarkError(f"metric {metric.name!r}: truth.json has no {metric.truth!r}; "
                             f"it has {sorted(truth)}")
    expected = _items(truth[metric.truth], f"truth {metric.truth!r}", metric)
    if outputs is None:
        return [0, 0, len(expected)]
    answered = _items(_measured(metric, outputs), f"output {metric.output!r}", metric)
    hashable = [repr(v) for v in answered], [repr(v) for v in expected]
    matched = sum((Counter(hashable[0]) & Counter(hashable[1])).values())
    return [matched, len(answered), len(expected)]


def pooled_value(kind: MetricKind, matched: int, answered: int, expected: int) -> float:
    """Precision, recall or F-score from pooled counts; a ratio with nothing to count is
    1 when nothing was wrong (no answers, no truths) and 0 otherwise."""
    if kind is MetricKind.PRECISION:
        return matched / answered if answered else float(expected == 0)
    if kind is MetricKind.RECALL:
        return matched / expected if expected else float(answered == 0)
    total = answered + expected
    return 2 * matched / total if total else 1.0


def score_case(metric: MetricSpec, outputs: dict[str, Any], truth: dict[str, Any]) -> float:
    """One answered case's score (a set metric's value on this case alone)."""
    if metric.kind is MetricKind.SUCCESS_RATE:
        return 1.0
    if metric.kind.pooled:
        return pooled_value(metric.kind, *case_counts(metric, outputs, truth))
    if metric.truth not in truth:
        raise BenchmarkError(f"metric {metric.name!r}: truth.json has no {metric.truth!r}; "
                             f"it has {sorted(truth)}")
    measured, expected = _measured(metric, outputs), truth[metric.truth]
    if metric.kind is MetricKind.EXACT_MATCH:
        return 1.0 if measured == expected else 0.0
    try:
        return abs(float(measured) - float(expected))
    except (TypeError, ValueError):
        raise BenchmarkError(f"metric {metric.name!r}: {measured!r} and {expected!r} are not "
                             "both numbers") from None


def aggregate(metric: MetricSpec, outcomes: Iterable[CaseOutcome]) -> float:
    """The metric over every case: the mean of the scores, a failed case counting as the
    failure value; a set metric from the counts summed over the cases."""
    outcomes = list(outcomes)
    if not outcomes:
        raise BenchmarkError(f"metric {metric.name!r}: no cases to score")
    if metric.kind.pooled:
        missing = [o.case for o in outcomes if metric.name not in o.counts]
        if missing:
            raise BenchmarkError(f"metric {metric.name!r}: case(s) {missing[:10]} have no "
                                 "counts")
        sums = np.sum([o.counts[metric.name] for o in outcomes], axis=0)
        return pooled_value(metric.kind, *(int(v) for v in sums))
    values = [o.scores.get(metric.name, metric.score_on_failure) if o.ok
              else metric.score_on_failure for o in outcomes]
    return float(np.mean(values))
