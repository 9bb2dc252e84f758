"""Benchmark: the fast ADMM simulator against the reference SDP (cvxpy + Clarabel), side by
side, on random grasps of every article of the test set (section 3.2.3 of the source; the
source ran ~4 simulations/s with SDPA on a 2 GHz dual core).

For each article: random one-point grasps and random two-point grasps (grippers 50–90% of
σ × the geodesic distance apart), each solved cold by both solvers; energy Σ(z_grasp − zᵢ)
gap relative to the SDP, max singular value, and simulations per second (the SDP's compile
time reported apart). One grasp per article with the grippers 1.5× farther apart than the
cloth reaches must be reported as non-convergence by both.

The machine this runs on is shared: wall-clock rates are per-solve medians (a solve that
lost its core to another process would otherwise dominate the mean), and the rate per
second of this process's CPU time is given too.

    .venv/bin/python services/cloth/bench/solvers.py [--grasps 10] [--out DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from brass_cloth.admm_solver import FastSolver
from brass_cloth.article import build_article
from brass_cloth.errors import SimulationDidNotConverge
from brass_cloth.evaluation import TEST_SET
from brass_cloth.library import gripper_positions
from brass_cloth.sdp_solver import ReferenceSolver
from brass_cloth.simulation import Grasp, make_grasp
from brass_cloth.strain import SIGMA, strain_operator


def random_grasps(article, rng: np.random.Generator, count: int) -> list[Grasp]:
    n = article.mesh.n_vertices
    grasps = []
    for k in range(count):
        if k % 3 == 0:
            grasps.append(make_grasp([int(rng.integers(n))], np.zeros((1, 3)), n))
            continue
        a, b = (int(v) for v in rng.choice(n, 2, replace=False))
        reach = SIGMA * article.geodesics[a, b]
        grasps.append(make_grasp([a, b], gripper_positions(rng.uniform(0.5, 0.9) * reach), n))
    return grasps


def refuses(solver, grasp: Grasp) -> bool:
    try:
        solver.solve(grasp)
    except SimulationDidNotConverge:
        return True
    return False


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--grasps", type=int, default=10, help="random grasps per article")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    rows, gaps, stretches, t_fast, t_ref = [], [], [], [], []
    cpu_fast: list[float] = []
    cpu_ref: list[float] = []
    sdp_failures: list[str] = []
    fast_failures: list[str] = []
    for spec in TEST_SET:
        article = build_article(spec)
        operator = strain_operator(article.mesh.vertices, article.mesh.faces)
        started = time.perf_counter()
        reference = ReferenceSolver(operator)
        fast = FastSolver(operator, article.mesh.vertices)
        grasps = random_grasps(article, rng, args.grasps)
        reference.solve(grasps[0])
        compile_s = time.perf_counter() - started
        a_gap, a_fast, a_ref, c_fast, c_ref = [], [], [], [], []
        for grasp in grasps:
            t0, p0 = time.perf_counter(), time.process_time()
            try:
                exact = reference.solve(grasp)
            except SimulationDidNotConverge:
                sdp_failures.append(spec.name)
                continue
            t1, p1 = time.perf_counter(), time.process_time()
            try:
                quick = fast.solve(grasp)
            except SimulationDidNotConverge:
                fast_failures.append(spec.name)
                continue
            t2, p2 = time.perf_counter(), time.process_time()
            a_ref.append(t1 - t0)
            a_fast.append(t2 - t1)
            c_ref.append(p1 - p0)
            c_fast.append(p2 - p1)
            a_gap.append((exact.energy - quick.energy) / exact.energy)
            stretches.append(quick.max_stretch)
        a, b = article.configurations[article.default_configuration]
        far = make_grasp([a, b], gripper_positions(1.5 * SIGMA * article.geodesics[a, b]),
                         article.mesh.n_vertices)
        infeasible = refuses(fast, far) and refuses(reference, far)
        rows.append((spec.name, article.mesh.n_faces, compile_s, 1 / np.median(a_ref),
                     1 / np.median(a_fast), len(c_fast) / sum(c_fast),
                     100 * max(np.abs(a_gap)), infeasible))
        gaps += a_gap
        t_fast += a_fast
        t_ref += a_ref
        cpu_fast += c_fast
        cpu_ref += c_ref
    lines = ["| article | triangles | SDP compile (s) | SDP sims/s | fast sims/s | fast sims per "
             "CPU-s | max energy gap | infeasible grasp refused by both |",
             "|---|---:|---:|---:|---:|---:|---:|---|"]
    lines += [f"| {r[0]} | {r[1]} | {r[2]:.2f} | {r[3]:.1f} | {r[4]:.0f} | {r[5]:.0f} | "
              f"{r[6]:.3f}% | {'yes' if r[7] else 'NO'} |" for r in rows]
    lines.append(f"| **all** | | | **{1 / np.median(t_ref):.1f}** | "
                 f"**{1 / np.median(t_fast):.0f}** | **{len(cpu_fast) / sum(cpu_fast):.0f}** | "
                 f"**{100 * max(np.abs(gaps)):.3f}%** "
                 f"(mean {100 * float(np.mean(np.abs(gaps))):.3f}%) | |")
    lines.append("")
    lines.append(f"Mean wall-clock rates, for comparison: SDP {len(t_ref) / sum(t_ref):.1f}/s, "
                 f"fast {len(t_fast) / sum(t_fast):.0f}/s; SDP per CPU-second "
                 f"{len(cpu_ref) / sum(cpu_ref):.1f}.")
    lines.append("")
    lines.append(f"Fast solver: max σ_max over all solves {max(stretches):.4f} (limit "
                 f"{SIGMA + 0.001:.3f}); {len(gaps)} grasps solved by both; the SDP failed on "
                 f"{len(sdp_failures)} {sorted(set(sdp_failures))}, the fast solver on "
                 f"{len(fast_failures)} the SDP solved {sorted(set(fast_failures))}. Source "
                 "(SDPA, 2 GHz dual core): ~4 sims/s.")
    table = "\n".join(lines)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "solvers.md").write_text(table + "\n")


if __name__ == "__main__":
    main()
