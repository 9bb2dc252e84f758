"""The task protocol schema of Section 5.4.1 of the source, versioned, plus a scoring rule.

A protocol fills the source's five categories of information:

1. ``task_description``: the main actions and expected outcome, no constraints;
2. ``setup_description``: target objects (YCB ids), their descriptions and initial poses,
   obstacles and clutter;
3. ``executor_description`` (robot / hardware / subject): the executor's initial state,
   the prior information it is given, the hardware or how a human subject is placed;
4. ``procedure``: the steps the person conducting the experiment takes;
5. ``execution_constraints``: how the task must be executed;

and a ``scoring_rule``: the metrics a result reports (the leaderboard's columns) and the
evidence a submitted result must carry. ``parse_protocol`` rejects an incomplete protocol
with the missing field named; the five protocols of Section 5.4.2 ship as JSON in
``brass_datasets/protocols/``.
"""

from __future__ import annotations

import json
from enum import Enum
from functools import cache
from importlib import resources
from typing import Any, Literal

import pydantic
from pydantic import BaseModel, ConfigDict, Field

from brass import NotFound

from .errors import ProtocolError

PROTOCOL_SCHEMA_VERSION = "1"
SLUG = r"^[a-z][a-z0-9_-]{1,62}$"
SEMVER = r"^\d+\.\d+\.\d+$"


class Direction(str, Enum):
    HIGHER_IS_BETTER = "higher"
    LOWER_IS_BETTER = "lower"


class ExecutorKind(str, Enum):
    ROBOT = "robot"
    HUMAN = "human"
    ANY = "any"


class EvidenceKind(str, Enum):
    VIDEO = "video"
    PHOTO = "photo"
    LOG = "log"
    DATA = "data"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SetupObject(_Strict):
    object: str = Field(min_length=1, description="the object's label, e.g. 025_mug")
    ycb_id: str | None = Field(None, description="Table 5.1 id, e.g. '25' or '70 (a-b)'")
    role: str = Field(min_length=1, description="what the object is for in the task")
    initial_pose: str = Field(min_length=1, description="where it starts, relative to the "
                              "others or to a printed layout")


class SetupDescription(_Strict):
    objects: list[SetupObject] = Field(min_length=1)
    layout: str = Field(min_length=1)
    obstacles: list[str] = Field(default_factory=list)


class ExecutorDescription(_Strict):
    executor: ExecutorKind
    initial_state: str = Field(min_length=1)
    prior_information: list[str] = Field(min_length=1)
    hardware: str = Field(min_length=1)


class ExecutionConstraints(_Strict):
    constraints: list[str] = Field(min_length=1)
    time_limit_s: float | None = Field(None, gt=0)


class ScoreMetric(_Strict):
    name: str = Field(pattern=r"^[a-z][a-z0-9_]{0,62}$")
    description: str = Field(min_length=1)
    unit: str
    direction: Direction


class ScoringRule(_Strict):
    metrics: list[ScoreMetric] = Field(min_length=1)
    primary_metric: str
    rule: str = Field(min_length=1, description="how a trial is scored, in words")
    trials: int = Field(ge=1)
    evidence: list[EvidenceKind] = Field(min_length=1, description="what a submitted result "
                                         "must carry")

    @pydantic.model_validator(mode="after")
    def _primary_is_a_metric(self) -> ScoringRule:
        names = [m.name for m in self.metrics]
        if self.primary_metric not in names:
            raise ValueError(f"primary_metric {self.primary_metric!r} is not one of {names}")
        return self


class TaskProtocol(_Strict):
    schema_version: Literal["1"]
    name: str = Field(pattern=SLUG)
    version: str = Field(pattern=SEMVER)
    title: str = Field(min_length=1)
    task_description: str = Field(min_length=1)
    setup_description: SetupDescription
    executor_description: ExecutorDescription
    procedure: list[str] = Field(min_length=1)
    execution_constraints: ExecutionConstraints
    scoring_rule: ScoringRule

    def metric(self, name: str) -> ScoreMetric | None:
        return next((m for m in self.scoring_rule.metrics if m.name == name), None)


def _where(error: Any) -> str:  # a pydantic ErrorDetails
    return ".".join(str(part) for part in error.get("loc", ())) or "(the protocol)"


def parse_protocol(data: dict[str, Any] | str) -> TaskProtocol:
    """A validated protocol; ProtocolError names the first missing or wrong field."""
    raw = json.loads(data) if isinstance(data, str) else data
    label = raw.get("name", "?") if isinstance(raw, dict) else "?"
    try:
        return TaskProtocol.model_validate(raw)
    except pydantic.ValidationError as exc:
        errors = exc.errors()
        missing = [_where(e) for e in errors if e["type"] == "missing"]
        if missing:
            raise ProtocolError(f"protocol {label!r}: missing field(s) {missing}",
                                missing=missing) from None
        first = errors[0]
        raise ProtocolError(f"protocol {label!r}: field {_where(first)!r}: {first['msg']}",
                            field=_where(first)) from None


@cache
def bundled_protocols() -> dict[str, TaskProtocol]:
    """The five protocols of Section 5.4.2, by name."""
    folder = resources.files("brass_datasets.protocols")
    out = {}
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".json"):
            protocol = parse_protocol(entry.read_text("utf-8"))
            out[protocol.name] = protocol
    return out


def find_protocol(name: str) -> TaskProtocol:
    protocols = bundled_protocols()
    if name not in protocols:
        raise NotFound(f"no task protocol {name!r}; protocols: {sorted(protocols)}")
    return protocols[name]
