"""Maximum-likelihood estimates of the HMM's parameters from training runs (section 3.3.1 of
the source: "We found the maximum likelihood estimates of our parameters using data from a
separate training set of articles").

A training run is what a robot recorded — heights, the vertices it held in turn, the final
grasp and contour — for an article whose record is known. μ and σ_h are the mean and
standard deviation of measured − simulated height; λ maximises the probability of the
observed lowest-point transitions; (f, d) maximise the likelihood of the DTW costs of the
correct (article, grasp state).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from brass_cloth.contour import canonical, configuration_contour, features
from brass_cloth.dtw import dtw_cost, fit_dtw_likelihood
from brass_cloth.errors import SimulationDidNotConverge
from brass_cloth.library import ArticleRecord, two_point_configuration
from brass_cloth.params import HmmParameters
from brass_cloth.simulation import ClothSolver
from brass_cloth.transitions import lowest_point_transitions
from scipy.optimize import minimize_scalar


@dataclass(frozen=True)
class TrainingRun:
    record: ArticleRecord
    heights: list[float]
    history: list[int]          # vertices held in turn; the last is the final new grasp
    held: tuple[int, int]       # final (left, right)
    separation: float
    contour: np.ndarray


def fit_parameters(runs: list[TrainingRun], solver_for: dict[str, ClothSolver],
                   start: HmmParameters | None = None) -> HmmParameters:
    params = start or HmmParameters()
    residuals = [h - run.record.hang_lengths[v] for run in runs
                 for h, v in zip(run.heights, run.history)]
    mu, sigma_h = float(np.mean(residuals)), float(max(np.std(residuals), 1e-3))
    lam = _fit_lambda(runs)
    costs = _true_dtw_costs(runs, solver_for)
    dtw = fit_dtw_likelihood(np.array(costs))
    return replace(params, lam=lam, mu=mu, sigma_h=sigma_h, f=dtw.f, d=dtw.d)


def _fit_lambda(runs: list[TrainingRun]) -> float:
    steps = [(run.record, a, b) for run in runs for a, b in zip(run.history, run.history[1:])]

    def negative_log_likelihood(lam: float) -> float:
        total = 0.0
        for record, held, lowest in steps:
            T = lowest_point_transitions(record.heights[[held]], lam)
            total -= float(np.log(max(T[0, lowest], 1e-300)))
        return total

    return float(minimize_scalar(negative_log_likelihood, bounds=(1.0, 400.0),
                                 method="bounded").x)


def _true_dtw_costs(runs: list[TrainingRun], solver_for: dict[str, ClothSolver]) -> list[float]:
    costs = []
    for run in runs:
        left_uv = np.array([run.separation / 2, 0.0])
        try:
            positions = two_point_configuration(run.record, run.held[0], run.held[1],
                                                run.separation, solver_for[run.record.name])
        except SimulationDidNotConverge:
            continue
        simulated = features(configuration_contour(positions, run.record.mesh.faces, left_uv))
        costs.append(dtw_cost(simulated, features(canonical(run.contour, left_uv))))
    return costs


def fit_on_simulated_robot(records: list[ArticleRecord], runs_per_article: int,
                           rng: np.random.Generator, transfers: int = 2) -> HmmParameters:
    """Fit the parameters on simulated-robot runs of training articles (XPBD cloth, not the
    convex model the HMM predicts with)."""
    from brass_cloth.library import fast_solver
    from brass_cloth.robot import SimulatedRobot

    runs = []
    for record in records:
        robot = SimulatedRobot(record.mesh, rng)
        for _ in range(runs_per_article):
            run = robot.disambiguation_run(transfers)
            runs.append(TrainingRun(record, run.heights, run.history, run.held, run.separation,
                                    run.contour))
    return fit_parameters(runs, {r.name: fast_solver(r) for r in records})
