"""The lowest-point transition model (section 3.2.2.1 of the source):

    P(v_j is lowest | a, v_i is held) = exp(λ d_ij) / Σ_k exp(λ d_ik)

with d_ij the vertical distance from v_i to v_j in the one-point simulation.
"""

from __future__ import annotations

import numpy as np


def lowest_point_transitions(heights: np.ndarray, lam: float) -> np.ndarray:
    """Row-stochastic N×N matrix T[i, j] = P(v_j lowest | v_i held)."""
    logits = lam * np.asarray(heights, dtype=float)
    logits -= logits.max(axis=1, keepdims=True)
    weights = np.exp(logits)
    np.fill_diagonal(weights, 0.0)
    return np.asarray(weights / weights.sum(axis=1, keepdims=True))
