"""The HMM over (article, grasp state) of section 3.2.2 of the source.

Protocol (section 3.2.2): the left gripper picks the article up at an unknown vertex; the
robot measures the height, grasps the lowest point with the free gripper and releases the
other, ``len(heights) − 1`` times (so the holder alternates, starting with the left); after
the last height it grasps the lowest point with the free gripper, holds the grippers
``separation_ratio × last height`` apart at equal height and observes the contour.

* prior: uniform over left-gripper single grasps, 1/(N_a |A|) (1/|A| per article, as meshes
  differ in N);
* transition: ``lowest_point_transitions`` (soft-max over simulated depths d_ij);
* height: N(h_sim + μ, σ_h²) at every single-gripper step (the source uses the last; every
  measured height is evidence, and each is given);
* contour: for the ``tracked_pairs`` most likely two-point grasp states of each article
  (the source tracked about 15), simulate, trace the silhouette, DTW against the observed
  contour, and weigh by the piecewise DTW-cost density. Untracked and infeasible states get
  probability zero.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from brass_cloth.contour import canonical, configuration_contour, features
from brass_cloth.dtw import DtwCostLikelihood, dtw_cost
from brass_cloth.errors import ClothInputError, SimulationDidNotConverge
from brass_cloth.library import ArticleRecord, two_point_configuration
from brass_cloth.params import HmmParameters
from brass_cloth.simulation import ClothSolver
from brass_cloth.transitions import lowest_point_transitions
from scipy.special import logsumexp


@dataclass(frozen=True)
class Hypothesis:
    article: str
    left: int
    right: int
    probability: float


@dataclass(frozen=True)
class Disambiguation:
    ranking: list[Hypothesis]
    article_probabilities: dict[str, float]
    held_belief: dict[str, np.ndarray]   # per article: P(a, v held) before the last grasp
    separation: float
    left_is_holder: bool


def check_heights(heights: np.ndarray, where: str = "heights") -> np.ndarray:
    h = np.asarray(heights, dtype=float).reshape(-1)
    if len(h) == 0:
        raise ClothInputError(f"input {where!r}: give at least one measured height (m)")
    if not np.isfinite(h).all() or (h <= 0).any():
        raise ClothInputError(f"input {where!r}: heights must be finite and > 0 m, got "
                              f"{h.tolist()}")
    return h


def single_grasp_beliefs(records: list[ArticleRecord], heights: np.ndarray,
                         params: HmmParameters) -> dict[str, np.ndarray]:
    """log P(a, v held, h_0..h_T) after the height sequence, per article."""
    total = sum(1 for _ in records)
    beliefs: dict[str, np.ndarray] = {}
    for record in records:
        n = record.mesh.n_vertices
        log_b = np.full(n, -math.log(n) - math.log(total))
        T = lowest_point_transitions(record.heights, params.lam)
        for step, height in enumerate(heights):
            if step > 0:
                log_b = _log_matvec(log_b, T)
            log_b = log_b + _log_normal(height, record.hang_lengths + params.mu, params.sigma_h)
        beliefs[record.name] = log_b
    return beliefs


def _log_matvec(log_b: np.ndarray, T: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.asarray(logsumexp(log_b[:, None] + np.log(T), axis=0))


def _log_normal(x: float, mean: np.ndarray, sd: float) -> np.ndarray:
    return np.asarray(-0.5 * ((x - mean) / sd) ** 2 - math.log(sd * math.sqrt(2 * math.pi)))


def disambiguate(records: list[ArticleRecord], heights: np.ndarray,
                 contours: list[np.ndarray], params: HmmParameters,
                 solver_for: Callable[[ArticleRecord], ClothSolver]) -> Disambiguation:
    """The posterior over (article, two-point grasp state) after heights and contours."""
    if not records:
        raise ClothInputError("input 'candidate_articles': give at least one candidate article")
    heights = check_heights(heights)
    separation = params.separation_ratio * float(heights[-1])
    left_is_holder = (len(heights) - 1) % 2 == 0
    left_uv = np.array([separation / 2, 0.0])
    observed = [features(canonical(c, left_uv)) for c in contours]
    likelihood = DtwCostLikelihood(params.f, params.d)
    held = single_grasp_beliefs(records, heights, params)
    scored: list[tuple[str, int, int, float]] = []
    for record in records:
        T = lowest_point_transitions(record.heights, params.lam)
        with np.errstate(divide="ignore"):
            joint = held[record.name][:, None] + np.log(T)   # [held, lowest]
        flat = np.argsort(-joint, axis=None)[:params.tracked_pairs]
        solver = solver_for(record)
        for index in flat:
            holder, lowest = np.unravel_index(index, joint.shape)
            log_p = float(joint[holder, lowest])
            if not np.isfinite(log_p):
                continue
            left, right = (int(holder), int(lowest)) if left_is_holder else \
                (int(lowest), int(holder))
            try:
                positions = two_point_configuration(record, left, right, separation, solver)
            except SimulationDidNotConverge:
                continue   # the grippers' separation tears this grasp state: impossible
            sim = features(configuration_contour(positions, record.mesh.faces, left_uv))
            log_p += sum(float(likelihood.log_pdf(dtw_cost(sim, obs))) for obs in observed)
            scored.append((record.name, left, right, log_p))
    if not scored:
        raise SimulationDidNotConverge(
            f"no tracked grasp state of {[r.name for r in records]} can be held with the "
            f"grippers {separation:.3f} m apart; check the heights")
    logs = np.array([s[3] for s in scored])
    probs = np.exp(logs - logsumexp(logs))
    order = np.argsort(-probs)
    ranking = [Hypothesis(scored[k][0], scored[k][1], scored[k][2], float(probs[k]))
               for k in order]
    marginals = {r.name: 0.0 for r in records}
    for hyp in ranking:
        marginals[hyp.article] += hyp.probability
    norm = logsumexp(np.concatenate(list(held.values())))
    held_belief = {name: np.exp(b - norm) for name, b in held.items()}
    return Disambiguation(ranking, marginals, held_belief, separation, left_is_holder)
