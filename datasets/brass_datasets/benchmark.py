"""``BenchmarkSpec`` (contract 10 of DESIGN.md): what a benchmark dataset measures.

A benchmark dataset is a Brass dataset laid out as::

    benchmark.json              this spec
    cases/<id>/inputs.msgpack   the method's inputs, a map in Brass binary encoding
    cases/<id>/truth.json       what a correct answer has, for the metrics

The spec names the task (the leaderboard's key), the service method every case calls,
and the metrics: each compares one output of a case with one value of its truth, and is
averaged over *all* cases, a failed case counting as the metric's ``failure_value``, so
failures are never dropped from the denominator. The set metrics (precision, recall,
F-score of a list output against a list in the truth, e.g. the labels recognised in a
scene) are pooled instead: matches, answers and truths are summed over the cases before
the ratio is taken, a failed case answering nothing.
"""

from __future__ import annotations

import json
import re
from enum import Enum
from pathlib import Path
from typing import Any, Literal

import pydantic
from pydantic import BaseModel, ConfigDict, Field

from brass import Encoding, encode
from brass._types import parse_type_name

from .errors import BenchmarkError
from .protocol import Direction

BENCHMARK_FILE = "benchmark.json"
CASES_FOLDER = "cases"
INPUTS_FILE = "inputs.msgpack"
TRUTH_FILE = "truth.json"
_CASE_RE = re.compile(rf"^{CASES_FOLDER}/([^/]+)/({INPUTS_FILE}|{TRUTH_FILE})$")


class MetricKind(str, Enum):
    EXACT_MATCH = "exact_match"        # 1 when the output equals the truth, else 0
    ABSOLUTE_ERROR = "absolute_error"  # |output - truth|
    SUCCESS_RATE = "success_rate"      # 1 for a case that answered, 0 for a failure
    PRECISION = "precision"            # pooled: matched / answered (lists as multisets)
    RECALL = "recall"                  # pooled: matched / expected
    F_SCORE = "f_score"                # pooled: 2·matched / (answered + expected)

    @property
    def pooled(self) -> bool:
        """Set metrics sum their counts over the cases rather than averaging scores."""
        return self in (MetricKind.PRECISION, MetricKind.RECALL, MetricKind.F_SCORE)


class ValueOf(str, Enum):
    """What of an output a metric compares."""

    VALUE = "value"                    # the output itself (Int, Float, String, ...)
    POINT_COUNT = "point_count"        # the finite points of a PointCloud
    LENGTH = "length"                  # the number of items of a T[...] output
    FIRST = "first"                    # the first item of a T[...] output (None if empty)


class MetricSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(pattern=r"^[a-z][a-z0-9_]{0,62}$")
    kind: MetricKind
    output: str | None = None          # the method's output; None for success_rate
    of: ValueOf = ValueOf.VALUE
    truth: str | None = None           # the key in truth.json
    failure_value: float | None = None  # what a failed case scores
    description: str = ""

    @property
    def direction(self) -> Direction:
        return (Direction.LOWER_IS_BETTER if self.kind is MetricKind.ABSOLUTE_ERROR
                else Direction.HIGHER_IS_BETTER)

    @property
    def score_on_failure(self) -> float:
        return 0.0 if self.failure_value is None else self.failure_value

    @pydantic.model_validator(mode="after")
    def _complete(self) -> MetricSpec:
        if self.kind is not MetricKind.SUCCESS_RATE and not (self.output and self.truth):
            raise ValueError(f"metric {self.name!r} ({self.kind.value}) needs 'output' and "
                             "'truth'")
        if self.kind.pooled and (self.of is not ValueOf.VALUE or self.failure_value is not None):
            raise ValueError(f"metric {self.name!r} ({self.kind.value}) compares a whole list "
                             "output with a list in the truth: no 'of', and no "
                             "'failure_value' (a failed case answers nothing)")
        if self.kind is MetricKind.ABSOLUTE_ERROR and self.failure_value is None:
            raise ValueError(f"metric {self.name!r}: an absolute error needs "
                             "'failure_value', the error a failed case counts as")
        return self


class BenchmarkSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    schema_version: Literal["1"] = "1"
    task: str = Field(pattern=r"^[a-z][a-z0-9_-]{1,62}$")
    method: str = Field(min_length=1)
    description: str = ""
    reference_service: str | None = None   # a service that solves it, e.g. brass/...
    data_mapping: dict[str, str] = Field(default_factory=dict)
    metrics: list[MetricSpec] = Field(min_length=1)
    primary_metric: str

    @pydantic.model_validator(mode="after")
    def _primary_is_a_metric(self) -> BenchmarkSpec:
        if self.primary_metric not in self.metric_names:
            raise ValueError(f"primary_metric {self.primary_metric!r} is not one of "
                             f"{self.metric_names}")
        return self

    @property
    def metric_names(self) -> list[str]:
        return [m.name for m in self.metrics]

    def select(self, names: list[str] | None) -> list[MetricSpec]:
        """The metrics called ``names`` (all when None), or BenchmarkError naming the
        task's metrics."""
        if not names:
            return list(self.metrics)
        unknown = [n for n in names if n not in self.metric_names]
        if unknown:
            raise BenchmarkError(f"metric(s) {unknown} are not defined for task "
                                 f"{self.task!r}; its metrics are {self.metric_names}",
                                 metrics=self.metric_names)
        return [m for m in self.metrics if m.name in names]


def parse_spec(text: str | bytes, where: str) -> BenchmarkSpec:
    try:
        return BenchmarkSpec.model_validate_json(text)
    except pydantic.ValidationError as exc:
        first = exc.errors()[0]
        field = ".".join(str(p) for p in first["loc"])
        at = f" field {field!r}" if field else ""
        raise BenchmarkError(f"{where}: {BENCHMARK_FILE}{at}: {first['msg']}",
                             field=field or None) from None


def case_ids(paths: list[str], where: str) -> list[str]:
    """The cases of a dataset from its file paths; each needs inputs and truth."""
    found: dict[str, set[str]] = {}
    for path in paths:
        match = _CASE_RE.match(path)
        if match:
            found.setdefault(match[1], set()).add(match[2])
    incomplete = sorted(c for c, files in found.items() if len(files) < 2)
    if incomplete:
        raise BenchmarkError(f"{where}: case(s) {incomplete[:10]} lack {INPUTS_FILE} or "
                             f"{TRUTH_FILE}")
    if not found:
        raise BenchmarkError(f"{where}: no cases ({CASES_FOLDER}/<id>/{INPUTS_FILE} and "
                             f"{TRUTH_FILE})")
    return sorted(found)


def encode_inputs(typed: dict[str, tuple[str, Any]]) -> bytes:
    """``{name: (Brass type name, value)}`` as the bytes of an ``inputs.msgpack``."""
    wire = {}
    for name, (type_name, value) in typed.items():
        kind = parse_type_name(type_name)
        wire[name] = kind.to_wire(kind.validate(value, f"input {name!r}"))
    return encode(wire, Encoding.BINARY)


def write_case(root: Path, case: str, typed_inputs: dict[str, tuple[str, Any]],
               truth: dict[str, Any]) -> None:
    """One case of a benchmark dataset under ``root``."""
    folder = root / CASES_FOLDER / case
    folder.mkdir(parents=True, exist_ok=True)
    (folder / INPUTS_FILE).write_bytes(encode_inputs(typed_inputs))
    (folder / TRUTH_FILE).write_text(json.dumps(truth, indent=1, sort_keys=True) + "\n")


def write_spec(root: Path, spec: BenchmarkSpec) -> None:
    root.mkdir(parents=True, exist_ok=True)
    (root / BENCHMARK_FILE).write_text(spec.model_dump_json(indent=2) + "\n")
