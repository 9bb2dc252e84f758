"""Scoring a case against its truth, and a metric over all cases (``BenchmarkSpec``).

A case that failed scores each metric's ``failure_value`` and stays in the mean.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .benchmark import MetricKind, MetricSpec, ValueOf
from .errors import BenchmarkError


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
    return value.tolist() if isinstance(value, np.ndarray) else value


def score_case(metric: MetricSpec, outputs: dict[str, Any], truth: dict[str, Any]) -> float:
    """One answered case's score."""
    if metric.kind is MetricKind.SUCCESS_RATE:
        return 1.0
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


def aggregate(metric: MetricSpec, scores: list[float | None]) -> float:
    """The mean over every case; ``None`` (a failed case) counts as the failure value."""
    if not scores:
        raise BenchmarkError(f"metric {metric.name!r}: no cases to score")
    values = [metric.score_on_failure if s is None else s for s in scores]
    return float(np.mean(values))
