"""Result records: what a benchmark run or a physical trial reports, as stored in the
results dataset and ranked by the leaderboards.

Two kinds of submission (``kind``):

- ``service``: a run of ``brass bench run``: the exact service and dataset versions, the
  metric values, every case's outcome (failures with their error), latency percentiles
  and the machine;
- ``protocol``: a physical trial of a task protocol (``protocol.py``): who executed it,
  the protocol version, the scoring rule's metrics, and the evidence the rule asks for.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from .protocol import Direction, EvidenceKind

RESULTS_SCHEMA_VERSION = "1"
RESULTS_DATASET = "brass/benchmark_results"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class CaseError(_Model):
    type: str
    status: int
    message: str


class CaseOutcome(_Model):
    case: str
    ok: bool
    latency_ms: float | None = None
    scores: dict[str, float] = Field(default_factory=dict)
    # per set metric: [matched, answered, expected] (kept for failed cases too)
    counts: dict[str, Annotated[list[int], Field(min_length=3, max_length=3)]] = Field(
        default_factory=dict)
    error: CaseError | None = None
    worker: str | None = None


class LatencySummary(_Model):
    count: int
    mean_ms: float
    p50_ms: float
    p90_ms: float
    p99_ms: float
    max_ms: float


class MachineInfo(_Model):
    hostname: str
    platform: str
    python: str
    cpus: int
    gateway: str


class ServiceResult(_Model):
    kind: Literal["service"] = "service"
    schema_version: Literal["1"] = "1"
    task: str
    service: str                    # ns/name
    service_version: str            # exact, 1.2.3
    method: str
    dataset: str                    # ns/name
    dataset_version: int
    metrics: dict[str, float]
    cases: int
    failed: int
    outcomes: list[CaseOutcome]
    latency: LatencySummary | None
    machine: MachineInfo
    started: float
    finished: float
    concurrency: int = 1

    @property
    def submitter(self) -> str:
        return f"{self.service}@{self.service_version}"


class Evidence(_Model):
    kind: EvidenceKind
    url: str = Field(min_length=1)
    description: str = ""


class ProtocolResult(_Model):
    kind: Literal["protocol"] = "protocol"
    schema_version: Literal["1"] = "1"
    task: str                       # the protocol's name
    protocol_version: str
    executor: str = Field(min_length=1, description="team, robot and gripper, or subject")
    metrics: dict[str, float]
    trials: int = Field(ge=1)
    evidence: list[Evidence] = Field(min_length=1)
    notes: str = ""

    @property
    def submitter(self) -> str:
        return self.executor


Submission = Annotated[ServiceResult | ProtocolResult, Field(discriminator="kind")]


class MetricInfo(_Model):
    name: str
    direction: Direction
    description: str = ""


class StoredResult(_Model):
    """A submission as the results dataset keeps it, with what the server added."""

    id: str
    submitted_at: float
    submitted_by: str
    task_metrics: list[MetricInfo]
    result: Submission
