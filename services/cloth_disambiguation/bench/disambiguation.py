"""Benchmark: the disambiguation experiments of section 3.3.2 (Table 3.1) on the simulated
robot, with the paper's numbers beside ours.

1. the HMM's parameters are fitted on simulated-robot runs of the training articles (not
   the test set);
2. 40 runs on the seven test articles (the source: 40 runs), each the source's protocol
   (pick up at a random point, two lowest-point regrasps, grasp the lowest point, look);
3. every run is disambiguated three times: with the correct article only (grasp accuracy
   within 5 cm), with four size variants ±10 cm in one dimension (article and grasp
   accuracy), and with all seven articles (article and grasp accuracy);
4. the contour observation update for five articles is timed (target: under 2 s);
5. PNGs: the belief over grasp states drawn on the mesh and the DTW alignment of the
   simulated and the observed contour, for one run of each article.

    .venv/bin/python services/cloth_disambiguation/bench/disambiguation.py [--runs 40]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from brass_cloth.contour import canonical, configuration_contour, features
from brass_cloth.dtw import dtw_alignment
from brass_cloth.evaluation import (
    TEST_SET,
    TRAINING_SET,
    build_or_load,
    grasp_within,
    size_variants,
    symmetry_maps,
    transfer_vertex,
)
from brass_cloth.library import ArticleRecord, fast_solver, two_point_configuration
from brass_cloth.params import HmmParameters
from brass_cloth.robot import DisambiguationRun, SimulatedRobot
from brass_cloth_disambiguation.fit import fit_on_simulated_robot
from brass_cloth_disambiguation.hmm import Disambiguation, disambiguate

PAPER = {"correct article only": (None, 94.87), "with transformed articles": (64.10, 94.87),
         "all test articles": (92.31, 89.74)}


def fitted_parameters(cache: Path, runs_per_article: int, seed: int) -> HmmParameters:
    training = build_or_load(list(TRAINING_SET), HmmParameters(), cache)
    return fit_on_simulated_robot(training, runs_per_article, np.random.default_rng(seed))


def score(result: Disambiguation, truth: ArticleRecord, run: DisambiguationRun,
          records: dict[str, ArticleRecord], maps: list[np.ndarray],
          same_size_only: bool) -> tuple[bool, bool]:
    """(article correct, grasp within 5 cm of the held points)."""
    top = result.ranking[0]
    article_ok = top.article == truth.name
    guess = records[top.article]
    if not article_ok and same_size_only:
        return False, False
    left, right = top.left, top.right
    if not article_ok:
        left = transfer_vertex(guess, truth, left)
        right = transfer_vertex(guess, truth, right)
    return article_ok, grasp_within((left, right), run.held, truth, maps)


def plot_run(out: Path, record: ArticleRecord, run: DisambiguationRun,
             result: Disambiguation, params: HmmParameters) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    top = result.ranking[0]
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.2))
    uv = record.mesh.vertices[:, :2]
    front = record.mesh.faces[: len(record.mesh.faces) // 2]
    for ax, side, title in ((axes[0], 0, "left gripper"), (axes[1], 1, "right gripper")):
        belief = np.zeros(record.mesh.n_vertices)
        for hyp in result.ranking:
            if hyp.article == record.name:
                belief[(hyp.left, hyp.right)[side]] += hyp.probability
        ax.triplot(uv[:, 0], uv[:, 1], front, color="0.8", lw=0.5)
        shown = belief > 1e-4
        scatter = ax.scatter(uv[shown, 0], uv[shown, 1], c=belief[shown], s=80, cmap="viridis",
                             vmin=0, vmax=max(belief.max(), 1e-9), zorder=3)
        truth = run.held[side]
        ax.plot(*uv[truth], "rx", ms=14, mew=3, zorder=4, label="actually held")
        ax.set_title(f"{record.name}: belief over the {title}'s vertex")
        ax.set_aspect("equal")
        ax.legend(loc="lower right")
        fig.colorbar(scatter, ax=ax, fraction=0.04)
    ax = axes[2]
    solver = fast_solver(record)
    positions = two_point_configuration(record, top.left, top.right, result.separation, solver) \
        if top.article == record.name else None
    left_uv = np.array([result.separation / 2, 0.0])
    observed = canonical(run.contour, left_uv)
    if positions is not None:
        simulated = configuration_contour(positions, record.mesh.faces, left_uv)
        path = dtw_alignment(features(simulated), features(observed))
        offset = np.array([np.ptp(observed[:, 0]) * 1.3, 0.0])
        ax.plot(*simulated.T, color="goldenrod", label="simulated (most likely state)")
        ax.plot(*(observed + offset).T, color="tab:blue", label="observed (robot camera)")
        for i, j in path[::6]:
            ax.plot([simulated[i, 0], observed[j, 0] + offset[0]],
                    [simulated[i, 1], observed[j, 1] + offset[1]], color="0.6", lw=0.5)
    ax.set_title("DTW alignment of the contours")
    ax.set_aspect("equal")
    ax.legend(loc="lower center", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / f"disambiguation_{record.name}.png", dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--training-runs", type=int, default=8, help="per training article")
    parser.add_argument("--seed", type=int, default=2011)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/brass-cloth-bench"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    params = fitted_parameters(args.cache, args.training_runs, args.seed)
    print(f"fitted on {len(TRAINING_SET)} training articles: {params}")
    variants = {s.name: size_variants(s) for s in TEST_SET}
    specs = list(TEST_SET) + [v for vs in variants.values() for v in vs]
    records = {r.name: r for r in build_or_load(specs, params, args.cache)}
    solvers = {name: fast_solver(r) for name, r in records.items()}
    maps = {s.name: symmetry_maps(records[s.name].mesh) for s in TEST_SET}
    rng = np.random.default_rng(args.seed + 1)
    tallies = {name: [0, 0] for name in PAPER}
    update_times: list[float] = []
    plotted: set[str] = set()
    for k in range(args.runs):
        spec = TEST_SET[k % len(TEST_SET)]
        truth = records[spec.name]
        run = SimulatedRobot(truth.mesh, rng, separation_ratio=params.separation_ratio) \
            .disambiguation_run(transfers=2)
        heights = np.array(run.heights)
        sets = {"correct article only": [spec.name],
                "with transformed articles": [spec.name] + [v.name for v in variants[spec.name]],
                "all test articles": [s.name for s in TEST_SET]}
        for setting, names in sets.items():
            t0 = time.perf_counter()
            result = disambiguate([records[n] for n in names], heights, [run.contour], params,
                                  lambda r: solvers[r.name])
            if setting == "with transformed articles":
                update_times.append(time.perf_counter() - t0)
            article_ok, grasp_ok = score(result, truth, run, records, maps[spec.name],
                                         same_size_only=setting == "all test articles")
            tallies[setting][0] += article_ok
            tallies[setting][1] += grasp_ok
            if setting == "all test articles" and spec.name not in plotted:
                plot_run(args.out, truth, run, result, params)
                plotted.add(spec.name)
        print(f"run {k + 1:2d}/{args.runs} {spec.name:18s} folded={run.folded!s:5s} "
              f"exp1 grasp={tallies['correct article only'][1]}  "
              f"exp2 article={tallies['with transformed articles'][0]}  "
              f"exp3 article={tallies['all test articles'][0]} grasp="
              f"{tallies['all test articles'][1]}", flush=True)
    n = args.runs
    lines = ["| candidate article set | correct article (paper) | correct article (ours) | "
             "correct grasp 5 cm (paper) | correct grasp 5 cm (ours) |",
             "|---|---:|---:|---:|---:|"]
    for setting, (paper_article, paper_grasp) in PAPER.items():
        ours_article, ours_grasp = tallies[setting]
        article_cells = ("—", "—") if paper_article is None else (
            f"{paper_article:.2f}%", f"{100 * ours_article / n:.2f}% ({ours_article}/{n})")
        lines.append(f"| {setting} | {article_cells[0]} | {article_cells[1]} | "
                     f"{paper_grasp:.2f}% | {100 * ours_grasp / n:.2f}% ({ours_grasp}/{n}) |")
    lines.append("")
    lines.append(f"Contour observation update, five articles (the correct one and four "
                 f"size variants): median {np.median(update_times):.2f} s, max "
                 f"{max(update_times):.2f} s (the source: 1–2 minutes). Parameters fitted on "
                 f"{len(TRAINING_SET)} training articles × {args.training_runs} runs: "
                 f"λ={params.lam:.1f}/m, μ={100 * params.mu:.1f} cm, σ_h={100 * params.sigma_h:.1f}"
                 f" cm, f={params.f:.2f}, d={params.d:.2f}. {n} runs, seed {args.seed}, "
                 f"{time.perf_counter() - started:.0f} s.")
    table = "\n".join(lines)
    print(table)
    (args.out / "disambiguation.md").write_text(table + "\n")


if __name__ == "__main__":
    main()
