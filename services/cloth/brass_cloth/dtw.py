"""Dynamic time warping between contours and the source's DTW-cost likelihood (section
3.2.2.3): cost φ(pᵢ, pⱼ) = ‖θ(pᵢ) − θ(pⱼ)‖ over weighted features, computed with
dtaidistance's C implementation, and

    P(c | a, g) = 1/(f + 1/d)                 if c < f
                  1/(f + 1/d) · e^{−d (c − f)} if c ≥ f

(the source prints e^{−d c} in the second branch; that density neither integrates to one
nor is continuous at f, so the shift by f, which gives both, is what is meant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from dtaidistance import dtw_ndim


def dtw_cost(simulated: np.ndarray, observed: np.ndarray) -> float:
    """DTW distance between two feature sequences (K×6)."""
    return float(dtw_ndim.distance_fast(np.ascontiguousarray(simulated, dtype=np.double),
                                        np.ascontiguousarray(observed, dtype=np.double)))


def dtw_alignment(simulated: np.ndarray, observed: np.ndarray) -> list[tuple[int, int]]:
    """The warping path as (simulated index, observed index) pairs."""
    path = dtw_ndim.warping_path(np.ascontiguousarray(simulated, dtype=np.double),
                                 np.ascontiguousarray(observed, dtype=np.double))
    return [(int(i), int(j)) for i, j in path]


def follow_alignment(path: list[tuple[int, int]], simulated_index: int) -> int:
    """The observed index the alignment maps a simulated index to (the middle of its run)."""
    matches = [j for i, j in path if i == simulated_index]
    return matches[len(matches) // 2]


@dataclass(frozen=True)
class DtwCostLikelihood:
    """The piecewise distribution over DTW costs: flat up to ``f``, exponential after."""

    f: float
    d: float

    def log_pdf(self, cost: np.ndarray | float) -> np.ndarray:
        c = np.asarray(cost, dtype=float)
        norm = -math.log(self.f + 1.0 / self.d)
        return np.asarray(np.where(c < self.f, norm, norm - self.d * (c - self.f)))


def fit_dtw_likelihood(costs: np.ndarray) -> DtwCostLikelihood:
    """Maximum-likelihood (f, d) from the DTW costs of correct (article, grasp) pairs: for
    each candidate f the best d is n_above / Σ(c − f) over costs above f."""
    c = np.sort(np.asarray(costs, dtype=float))
    best: tuple[float, float, float] | None = None
    for f in np.quantile(c, np.linspace(0.0, 0.95, 60)):
        above = c[c >= f] - f
        if len(above) == 0 or above.sum() <= 0:
            continue
        d = len(above) / above.sum()
        loglik = float(DtwCostLikelihood(float(f), float(d)).log_pdf(c).sum())
        if best is None or loglik > best[0]:
            best = (loglik, float(f), float(d))
    if best is None:
        return DtwCostLikelihood(float(c.max()), 1.0)
    return DtwCostLikelihood(best[1], best[2])
