"""Benchmark: the end-to-end task of section 3.3.3 (Table 3.2) on the simulated robot, with
the paper's numbers beside ours: 30 runs of disambiguation (all seven test articles as
candidates) followed by the reconfiguration phase — plan the regrasps with
brass/cloth_reconfigure's ``plan``, and at each step lay the cloth down, look at it, locate
the next grasp points with ``grasp_points`` and regrasp there — until the article is held
in its desired configuration (shirts by the shoulders, pants by the hips, the skirt by the
waist, the towel by two corners). Both services run in-process on the same article
dataset the platform would map.

Failure reasons: the robot could not reach a grasp point (its arms reach 0.95 m from a
point above the table's centre line), the disambiguation reported a wrong article or grasp
state, no plan exists, or the final grasp missed the desired points by more than 5 cm.

    .venv/bin/python services/cloth_reconfigure/bench/end_to_end.py [--runs 30]
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np
from brass_cloth.evaluation import (
    TEST_SET,
    TRAINING_SET,
    build_or_load,
    grasp_within,
    library_root,
    symmetry_maps,
)
from brass_cloth.library import write_library
from brass_cloth.params import HmmParameters
from brass_cloth.robot import SimulatedRobot
from brass_cloth_disambiguation.fit import fit_on_simulated_robot
from brass_cloth_disambiguation.service import ClothDisambiguation
from brass_cloth_reconfigure.service import ClothReconfigure

from brass import ValidationError
from brass._resources import DataResource

PAPER = {"success": 20, "could not reach a grasp point": 9,
         "incorrect estimated grasp state": 1}


def attach(service, root: Path):
    service.data_resources["articles"] = DataResource("articles", "bench/articles", 1, root)
    service.load_articles()
    return service


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--training-runs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=2011)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/brass-cloth-bench"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    started = time.perf_counter()
    training = build_or_load(list(TRAINING_SET), HmmParameters(), args.cache)
    params = fit_on_simulated_robot(training, args.training_runs,
                                    np.random.default_rng(args.seed))
    records = {r.name: r for r in build_or_load(list(TEST_SET), params, args.cache)}
    root = library_root(list(TEST_SET), params, args.cache)
    write_library(root, list(records.values()), params)
    hmm, planner = attach(ClothDisambiguation(), root), attach(ClothReconfigure(), root)
    names = [s.name for s in TEST_SET]
    rng = np.random.default_rng(args.seed + 2)
    outcomes: Counter[str] = Counter()
    steps: list[int] = []
    for k in range(args.runs):
        spec = TEST_SET[k % len(TEST_SET)]
        truth = records[spec.name]
        maps = symmetry_maps(truth.mesh)
        robot = SimulatedRobot(truth.mesh, rng, separation_ratio=params.separation_ratio)
        run = robot.disambiguation_run(transfers=2)
        articles, states, _, _ = hmm.disambiguate(np.array(run.heights), [run.contour], names)
        estimate = (int(states[0][0]), int(states[0][1]))
        outcome = execute(planner, robot, truth, maps, articles[0], estimate, run)
        if outcome[0] == "success":
            steps.append(outcome[1])
        outcomes[outcome[0]] += 1
        print(f"run {k + 1:2d}/{args.runs} {spec.name:18s} -> {outcome[0]}", flush=True)
    reasons = ["success", "could not reach a grasp point", "incorrect estimated grasp state",
               "incorrect estimated article", "no plan", "final grasp off by > 5 cm"]
    n = args.runs
    lines = ["| outcome | paper | ours |", "|---|---:|---:|"]
    for reason in reasons:
        paper = f"{PAPER[reason]}/30" if reason in PAPER else "—"
        label = "**overall success rate**" if reason == "success" else f"failure: {reason}"
        lines.append(f"| {label} | {paper} | {outcomes[reason]}/{n} |")
    lines.append("")
    lines.append(f"{n} runs on the seven test articles, seed {args.seed}; successful plans "
                 f"took {np.mean(steps) if steps else float('nan'):.1f} regrasps on average; "
                 f"{time.perf_counter() - started:.0f} s.")
    table = "\n".join(lines)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "end_to_end.md").write_text(table + "\n")


def execute(planner: ClothReconfigure, robot: SimulatedRobot, truth, maps, article: str,
            estimate: tuple[int, int], run) -> tuple[str, int]:
    if article != truth.name:
        return "incorrect estimated article", 0
    estimate_ok = grasp_within(estimate, run.held, truth, maps)
    try:
        plan, separations = planner.plan(article, list(estimate), "")
    except ValidationError:
        return "no plan", 0
    positions, held = run.positions, run.held
    for k in range(len(plan) - 1):
        current = [int(v) for v in plan[k]]
        target = [int(v) for v in plan[k + 1]]
        contour = robot.observe_contour(positions)
        sep = float(separations[k]) if k > 0 else run.separation
        points, _ = planner.grasp_points(article, current, sep, target, contour)
        result = robot.regrasp(positions, points[:, :2], float(separations[k + 1]))
        if result is None:
            return "could not reach a grasp point", 0
        held, positions = result
    goal = truth.configurations[truth.default_configuration]
    if grasp_within(goal, held, truth, maps) or grasp_within(goal[::-1], held, truth, maps):
        return "success", len(plan) - 1
    return ("final grasp off by > 5 cm" if estimate_ok else "incorrect estimated grasp state"), 0


if __name__ == "__main__":
    main()
