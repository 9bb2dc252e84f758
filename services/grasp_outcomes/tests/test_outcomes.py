"""Grasp regions, the pooled estimator (error shrinks as simulated robots report), and the
service's methods on a writable resource in this process (the platform tests are in
tests/test_grasp_outcomes.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from brass import Pose, ValidationError, WritableResource
from brass._resources import ChangeKind
from brass_grasp_outcomes.outcomes import (
    REGIONS,
    Outcome,
    OutcomeInputError,
    check_label,
    estimate_all,
    estimate_object,
    grasp_region,
    read_outcomes,
)
from brass_grasp_outcomes.service import GraspOutcomes

# Gripper orientations (x, y, z, w) whose +z approach axis points along -face.
FROM = {"top": (1.0, 0.0, 0.0, 0.0),                          # z -> -z: coming down
        "bottom": (0.0, 0.0, 0.0, 1.0),                       # z -> +z: coming up
        "side+x": (0.0, -np.sqrt(0.5), 0.0, np.sqrt(0.5)),    # z -> -x
        "side-x": (0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)),     # z -> +x
        "side+y": (np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)),     # z -> -y
        "side-y": (-np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5))}    # z -> +y


def grasp(region: str, position: tuple[float, float, float] = (0, 0, 0.1)) -> Pose:
    return Pose(position, FROM[region], frame="object")


@pytest.mark.parametrize("region", REGIONS)
def test_a_grasp_lands_in_the_region_it_approaches(region):
    assert grasp_region(grasp(region).matrix()[:3, :3]) == region


def test_a_slightly_tilted_top_grasp_is_still_top():
    tilt = Pose((0, 0, 0), (np.sin(2.8 / 2), 0, 0, np.cos(2.8 / 2)))  # 160° about x
    assert grasp_region(tilt.matrix()[:3, :3]) == "top"


def test_labels_are_folder_names():
    assert check_label("plastic_banana") == "plastic_banana"
    for bad in ("../etc", "a/b", "", ".hidden", "x" * 101):
        with pytest.raises(OutcomeInputError, match="expected a folder name"):
            check_label(bad)


def test_report_lines_round_trip():
    outcome = Outcome("mug", "top", True, "r1", (0.0, 0.1, 0.2), (0.0, 0.0, 0.0, 1.0), 5.0)
    assert read_outcomes(outcome.to_line() * 2 + "\n") == [outcome, outcome]


def test_regions_without_reports_borrow_the_objects_pooled_rate():
    reports = [Outcome("mug", "top", True)] * 8 + [Outcome("mug", "top", False)] * 2
    mug = estimate_object("mug", reports)
    assert mug.attempts == 10 and mug.rate == pytest.approx(9 / 12)
    assert mug.regions["side+x"].attempts == 0
    assert mug.regions["side+x"].rate == pytest.approx(mug.rate)
    top = mug.regions["top"]
    assert top.lower < top.rate < top.upper and top.rate == pytest.approx((8 + 3) / 14)
    assert mug.best().region == "top"
    more = estimate_object("mug", reports * 10).regions["top"]
    assert more.upper - more.lower < top.upper - top.lower  # more reports, sharper


def simulate(hidden: dict[tuple[str, str], float], robots: int, reports: int,
             seed: int) -> list[Outcome]:
    """``robots`` robots, each trying random (object, region) grasps that succeed with the
    hidden probability, ``reports`` attempts each."""
    rng = np.random.default_rng(seed)
    keys = sorted(hidden)
    out = []
    for step in range(reports):
        for robot in range(robots):
            label, region = keys[rng.integers(len(keys))]
            out.append(Outcome(label, region, bool(rng.random() < hidden[label, region]),
                               f"robot-{robot}", time=float(step)))
    return out


def mean_error(hidden: dict[tuple[str, str], float], outcomes: list[Outcome]) -> float:
    estimates = estimate_all(outcomes)
    return float(np.mean([abs(estimates[o].regions[r].rate - p) for (o, r), p in
                          hidden.items()]))


def test_estimates_converge_to_hidden_success_rates_as_reports_grow():
    hidden = {("mug", "top"): 0.9, ("mug", "side+x"): 0.4, ("mug", "bottom"): 0.05,
              ("banana", "top"): 0.7, ("banana", "side-y"): 0.2}
    runs = [simulate(hidden, robots=4, reports=2000, seed=seed) for seed in range(5)]
    errors = [float(np.mean([mean_error(hidden, run[:n]) for run in runs]))
              for n in (20, 200, 2000, 8000)]  # averaged over 5 seeded simulations
    assert errors == sorted(errors, reverse=True), errors
    assert errors[-1] < 0.02 < 0.1 < errors[0]


class Committed:
    """A writable resource over a folder, with commits applied to the folder (what the
    worker and the dataset store do on the platform)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        root.mkdir(parents=True, exist_ok=True)

    def resource(self) -> WritableResource:
        return WritableResource("outcomes", "lab/grasps", 1, self.root, writable=True)

    def commit(self, resource: WritableResource) -> None:
        for change in resource.changes.values():
            assert change.kind is ChangeKind.APPEND and change.source is not None
            target = self.root / change.path
            target.parent.mkdir(parents=True, exist_ok=True)
            with open(target, "ab") as out:
                out.write(change.source.read_bytes())
        resource.discard()


def call(dataset: Committed, method: str, *args: object) -> object:
    service = GraspOutcomes()
    resource = dataset.resource()
    service.data_resources["outcomes"] = resource
    result = getattr(service, method)(*args)
    dataset.commit(resource)
    return result


def test_the_service_reports_and_answers_from_the_dataset(tmp_path):
    dataset = Committed(tmp_path / "grasps")
    assert call(dataset, "report", "mug", grasp("top"), True, "r1") == ("top", 1)
    assert call(dataset, "report", "mug", grasp("top"), False, "r2") == ("top", 2)
    batch = [{"object": "bowl", "grasp": {"position": [0, 0, 0], "orientation": FROM["side+y"]},
              "success": True, "robot": "r3"}] * 5
    assert call(dataset, "report_many", batch) == 5
    rate, lower, upper, reports = call(dataset, "success_rate", "bowl", grasp("side+y"))
    assert reports == 5 and lower < rate < upper and rate > 0.8
    stats = call(dataset, "statistics", "")
    assert stats["reports"] == 7 and set(stats["objects"]) == {"bowl", "mug"}
    assert stats["objects"]["mug"]["regions"]["top"]["attempts"] == 2
    assert call(dataset, "best_region", "bowl")[0] == "side+y"
    assert (tmp_path / "grasps" / "reports" / "mug.jsonl").read_text().count("\n") == 2


def test_bad_reports_name_what_is_wrong(tmp_path):
    dataset = Committed(tmp_path / "grasps")
    with pytest.raises(ValidationError, match="object label '../x'"):
        call(dataset, "report", "../x", grasp("top"), True, "r1")
    with pytest.raises(ValidationError, match=r"'reports'\[1\]: expected an object"):
        call(dataset, "report_many", [{"object": "mug", "grasp": {"position": [0, 0, 0],
                                       "orientation": [0, 0, 0, 1]}, "success": True}, 7])
    with pytest.raises(ValidationError, match=r"'reports'\[0\].grasp.orientation"):
        call(dataset, "report_many", [{"object": "mug", "grasp": {"position": [0, 0, 0],
                                       "orientation": [0, 0, 0, 2]}, "success": True}])
    assert not (tmp_path / "grasps" / "reports").exists()
