"""Levenberg-Marquardt for large sparse least-squares problems (the joint calibration).

The Jacobian is estimated by forward differences, perturbing groups of columns that share
no residual at once (greedy colouring of the sparsity pattern), and each step solves the
damped normal equations (J^T J + lambda diag(J^T J)) dx = -J^T r, which stay small (one row
per parameter). On the calibration problem this is minutes faster than scipy's
``least_squares`` with a sparse Jacobian, whose LSMR inner solver converges slowly on its
poorly scaled columns (camera intrinsics in pixels next to rotations in radians).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix, csc_matrix


@dataclass
class LMResult:
    x: np.ndarray
    cost: float        # 0.5 * sum r^2 at x
    initial_cost: float
    iterations: int
    evaluations: int


def column_groups(pattern: csc_matrix) -> list[np.ndarray]:
    """Columns grouped so that no two in a group touch the same residual."""
    n_rows, n_cols = pattern.shape
    used: list[np.ndarray] = []
    members: list[list[int]] = []
    for col in range(n_cols):
        rows = pattern.indices[pattern.indptr[col]:pattern.indptr[col + 1]]
        for g, mask in enumerate(used):
            if not mask[rows].any():
                mask[rows] = True
                members[g].append(col)
                break
        else:
            mask = np.zeros(n_rows, bool)
            mask[rows] = True
            used.append(mask)
            members.append([col])
    return [np.array(m) for m in members]


def jacobian(fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray, r0: np.ndarray,
             pattern: csc_matrix, groups: list[np.ndarray]) -> csc_matrix:
    steps = 1e-6 * np.maximum(1.0, np.abs(x))
    rows_all, cols_all, vals_all = [], [], []
    for group in groups:
        shifted = x.copy()
        shifted[group] += steps[group]
        diff = fun(shifted) - r0
        for col in group:
            rows = pattern.indices[pattern.indptr[col]:pattern.indptr[col + 1]]
            rows_all.append(rows)
            cols_all.append(np.full(len(rows), col))
            vals_all.append(diff[rows] / steps[col])
    return coo_matrix((np.concatenate(vals_all), (np.concatenate(rows_all),
                                                  np.concatenate(cols_all))),
                      shape=pattern.shape).tocsc()


def levenberg_marquardt(fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                        pattern: csc_matrix, max_iterations: int = 30,
                        ftol: float = 1e-9) -> LMResult:
    """Minimise 0.5 * |fun(x)|^2 from ``x0``; ``pattern`` marks the Jacobian's non-zeros."""
    pattern = csc_matrix(pattern)
    groups = column_groups(pattern)
    x = np.asarray(x0, float).copy()
    r = fun(x)
    cost = initial = 0.5 * float(r @ r)
    damping, evaluations, iteration = 1e-3, 1, 0
    for iteration in range(1, max_iterations + 1):  # noqa: B007 (reported below)
        J = jacobian(fun, x, r, pattern, groups)
        evaluations += len(groups)
        JtJ = (J.T @ J).toarray()
        g = J.T @ r
        diag = np.maximum(np.diag(JtJ), 1e-12)
        improved = False
        for _ in range(10):
            try:
                dx = np.linalg.solve(JtJ + damping * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                damping *= 10
                continue
            candidate = fun(x + dx)
            evaluations += 1
            new_cost = 0.5 * float(candidate @ candidate)
            if np.isfinite(new_cost) and new_cost < cost:
                improved = True
                relative = (cost - new_cost) / max(cost, 1e-300)
                x, r, cost = x + dx, candidate, new_cost
                damping = max(damping / 3, 1e-9)
                break
            damping *= 10
        if not improved or relative < ftol:
            break
    return LMResult(x, cost, initial, iteration, evaluations)
