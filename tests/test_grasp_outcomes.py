"""Collective learning through the platform: simulated robots with hidden grasp success
rates report into one shared writable dataset through the bundled brass/grasp_outcomes,
the estimates' error shrinks as reports arrive, and every replica answers from everyone's
reports."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

import brass
from brass._dataset_transfer import DatasetTransfer
from brass._instances import load_service_class
from brass_registry.bundled import BUNDLED as BUNDLED_SERVICES
from conftest import wait_for

BUNDLED = "brass/grasp_outcomes@1.0.0"
# Hidden success probabilities per (object, region) and a gripper orientation per region
# (x, y, z, w) whose approach axis comes from that face.
HIDDEN = {("mug", "top"): 0.9, ("mug", "side+x"): 0.35, ("mug", "bottom"): 0.05,
          ("banana", "top"): 0.7, ("banana", "side-y"): 0.2}
ORIENTATION = {"top": [1.0, 0.0, 0.0, 0.0], "bottom": [0.0, 0.0, 0.0, 1.0],
               "side+x": [0.0, -0.5 ** 0.5, 0.0, 0.5 ** 0.5],
               "side-y": [-0.5 ** 0.5, 0.0, 0.0, 0.5 ** 0.5]}


def new_dataset(platform: Any, tmp_path: Any, name: str) -> str:
    empty = tmp_path / name.replace("/", "_")
    empty.mkdir()
    DatasetTransfer(platform.client(), progress=False).push(empty, name)
    return name


def attempts(rng: np.random.Generator, robot: str, count: int) -> list[dict[str, Any]]:
    keys = sorted(HIDDEN)
    out = []
    for _ in range(count):
        label, region = keys[rng.integers(len(keys))]
        out.append({"object": label, "robot": robot,
                    "success": bool(rng.random() < HIDDEN[label, region]),
                    "grasp": {"position": [0.0, 0.0, 0.05], "orientation": ORIENTATION[region]}})
    return out


def error_of(statistics: dict[str, Any]) -> float:
    return float(np.mean([abs(statistics["objects"][o]["regions"][r]["rate"] - p)
                          for (o, r), p in HIDDEN.items()]))


def test_grasp_outcomes_is_bundled(platform):
    wait_for(lambda: platform.live_workers(BUNDLED), 60,
             what="the bundled grasp outcomes worker")
    manifest = platform.client().manifest(brass.ServiceRef.parse("brass/grasp_outcomes"))
    assert [r.name for r in manifest.data_resources if r.writable] == ["outcomes"]


def test_estimates_improve_as_simulated_robots_report(platform, tmp_path):
    dataset = new_dataset(platform, tmp_path, "robots/grasp_learning")
    wait_for(lambda: platform.live_workers(BUNDLED), 60,
             what="the bundled grasp outcomes worker")
    rngs = {f"robot-{n}": np.random.default_rng(n) for n in range(3)}
    robots = {name: platform.connect("brass://brass/grasp_outcomes",
                                     data_mapping={"outcomes": dataset}) for name in rngs}
    reader = platform.connect("brass://brass/grasp_outcomes", data_mapping={"outcomes": dataset})
    def report(name: str, count: int) -> int:
        return int(robots[name].report_many(attempts(rngs[name], name, count)))

    errors, reported = {}, 0
    with ThreadPoolExecutor(len(robots)) as pool:
        for round_size in (5, 15, 80, 300):  # reports per robot, cumulative 15 ... 1200
            # the robots report at the same time, into the same files
            assert sum(pool.map(report, robots, [round_size] * len(robots))) == (
                round_size * len(robots))
            reported += round_size * len(robots)
            statistics = reader.statistics("")
            assert statistics["reports"] == reported  # concurrent reports: none lost
            errors[reported] = error_of(statistics)
    assert list(errors.values()) == sorted(errors.values(), reverse=True), errors
    assert errors[1200] < 0.06 < errors[15], errors
    region, rate, count = reader.best_region("mug")
    assert region == "top" and abs(rate - 0.9) < 0.1 and count > 50


def test_a_second_replica_answers_from_the_first_ones_reports(platform, tmp_path):
    dataset = new_dataset(platform, tmp_path, "robots/grasp_shared")
    # the bundled class, under a test name with two replicas of its own
    entry = next(b.entry for b in BUNDLED_SERVICES if b.reference == "brass/grasp_outcomes")
    platform.load(load_service_class(entry), "test/grasp_shared", replicas=2)
    robot = platform.connect("brass://test/grasp_shared", data_mapping={"outcomes": dataset})
    top = brass.Pose([0, 0, 0.05], ORIENTATION["top"])
    reporters: list[str] = []
    while len(set(reporters)) < 2 and len(reporters) < 200:  # until both served a report
        result = robot.report.call("mug", top, len(reporters) % 4 != 0, "robot-a")
        assert result.values() == ("top", len(reporters) + 1)  # each sees all before it
        reporters.append(result.meta["worker"])
    assert len(set(reporters)) == 2
    answered: dict[str, int] = {}

    def both_replicas_answered() -> bool:
        result = robot.statistics.call("mug")
        answered[result.meta["worker"]] = result.values()["reports"]
        return len(answered) == 2

    wait_for(both_replicas_answered, 60, interval_s=0, what="both replicas to answer")
    assert answered == {worker: len(reporters) for worker in set(reporters)}
