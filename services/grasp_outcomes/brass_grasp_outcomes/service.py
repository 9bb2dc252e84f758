"""The Brass wrapper of ``outcomes``: robots report grasp outcomes into one shared writable
dataset (``reports/<object>.jsonl``, one JSON object per line) and ask for estimates
learned from everyone's reports.

The service keeps nothing between calls: a report is an append to the mapped dataset,
committed as a new version when the call succeeds (concurrent reports from many robots and
replicas merge, none is lost), and every query reads the version the gateway resolved for
it, so any replica answers with every report committed before the call.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from brass import (
    Bool,
    DataResource,
    Float,
    Int,
    Json,
    Pose,
    Service,
    String,
    ValidationError,
    data_resource,
    input,
    output,
)

from .outcomes import (
    ObjectEstimate,
    Outcome,
    OutcomeInputError,
    check_label,
    estimate_object,
    grasp_region,
    read_outcomes,
)

MAX_BATCH = 10_000


@contextmanager
def _as_validation_errors() -> Iterator[None]:
    try:
        yield
    except OutcomeInputError as exc:
        raise ValidationError(str(exc)) from None


def _reports_path(label: str) -> str:
    return f"reports/{check_label(label)}.jsonl"


def _outcome(label: str, grasp: Pose, success: bool, robot: str) -> Outcome:
    return Outcome(check_label(label), grasp_region(grasp.matrix()[:3, :3]), bool(success),
                   robot, tuple(grasp.position.tolist()), tuple(grasp.orientation.tolist()),
                   time.time())


def _read(resource: DataResource, label: str) -> list[Outcome]:
    path = _reports_path(label)
    if not resource.exists(path):
        return []
    with resource.open(path, "r") as f:
        return read_outcomes(f.read())


def _labels(resource: DataResource) -> list[str]:
    if not resource.exists("reports"):
        return []
    return [name[: -len(".jsonl")] for name in resource.listdir("reports")
            if name.endswith(".jsonl")]


@data_resource("outcomes", type="binary", writable=True,
               doc="the shared dataset of grasp reports (reports/<object>.jsonl)")
class GraspOutcomes(Service):
    """Collective grasp learning: report outcomes, ask for success rates per grasp region."""

    version = "1.0.0"

    def _estimate(self, label: str) -> ObjectEstimate:
        with _as_validation_errors():
            return estimate_object(label, _read(self.data_resources["outcomes"], label))

    @input(String, "object")
    @input(Pose, "grasp")
    @input(Bool, "success")
    @input(String, "robot")
    @output(String, "region")
    @output(Int, "reports")
    def report(self, object: str, grasp: Pose, success: bool, robot: str) -> tuple[str, int]:
        """Record one grasp attempt; answers its region and how many reports that region of
        the object has now (as of the version this call started from)."""
        with _as_validation_errors():
            outcome = _outcome(object, grasp, success, robot)
        resource = self.data_resources["outcomes"]
        seen = sum(1 for o in _read(resource, object) if o.region == outcome.region)
        with resource.open(_reports_path(object), "a") as f:
            f.write(outcome.to_line())
        return outcome.region, seen + 1

    @input(Json, "reports")
    @output(Int, "stored")
    def report_many(self, reports: Any) -> int:
        """Record a batch: a list of ``{"object", "grasp": {"position", "orientation"},
        "success", "robot"}`` (a robot that buffers its attempts sends them at once)."""
        if not isinstance(reports, list) or len(reports) > MAX_BATCH:
            raise ValidationError(f"input 'reports': expected a list of at most {MAX_BATCH} "
                                  "reports")
        lines: dict[str, list[str]] = {}
        for index, item in enumerate(reports):
            where = f"input 'reports'[{index}]"
            if not isinstance(item, dict) or not {"object", "grasp", "success"} <= set(item):
                raise ValidationError(f"{where}: expected an object with 'object', 'grasp' "
                                      "and 'success'")
            grasp = Pose.from_wire(item["grasp"], f"{where}.grasp")
            with _as_validation_errors():
                outcome = _outcome(item["object"], grasp, bool(item["success"]),
                                   str(item.get("robot", "")))
            lines.setdefault(outcome.object, []).append(outcome.to_line())
        resource = self.data_resources["outcomes"]
        for label, text in lines.items():
            with resource.open(_reports_path(label), "a") as f:
                f.write("".join(text))
        return len(reports)

    @input(String, "object")
    @input(Pose, "grasp")
    @output(Float, "rate")
    @output(Float, "lower")
    @output(Float, "upper")
    @output(Int, "reports")
    def success_rate(self, object: str, grasp: Pose) -> tuple[float, float, float, int]:
        """The estimated success probability of a grasp like this one (same object and
        region), with a 95% interval and the number of reports behind it."""
        region = grasp_region(grasp.matrix()[:3, :3])
        estimate = self._estimate(object).regions[region]
        return estimate.rate, estimate.lower, estimate.upper, estimate.attempts

    @input(String, "object")
    @output(Json, "statistics")
    def statistics(self, object: str) -> dict[str, Any]:
        """Estimates per region of one object, or of every reported object for ''."""
        resource = self.data_resources["outcomes"]
        labels = [object] if object else _labels(resource)
        estimates = {label: self._estimate(label) for label in labels}
        return {"reports": sum(e.attempts for e in estimates.values()),
                "objects": {label: e.to_json() for label, e in estimates.items()}}

    @input(String, "object")
    @output(String, "region")
    @output(Float, "rate")
    @output(Int, "reports")
    def best_region(self, object: str) -> tuple[str, float, int]:
        """Where to grasp ``object``, by everyone's reports so far."""
        best = self._estimate(object).best()
        return best.region, best.rate, best.attempts
