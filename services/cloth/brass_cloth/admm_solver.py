"""The fast simulator: the same convex problem as ``sdp_solver`` (section 3.2.3 of the
source) solved by ADMM with a pre-factored linear system and warm starts.

Splitting ``Z_e = F_e(X)`` gives the over-relaxed scaled iteration (Boyd et al., "Distributed
optimization and statistical learning via ADMM", §3.1 and §3.4.3; the local/global form
projective dynamics uses, Overby et al. 2017):

    X ← argmin γΣzᵢ + ρ/2 Σₑ aₑ‖F_e(X) − Z_e + U_e‖²   (grasped rows fixed)
    Z ← Π_σ(α F(X) + (1−α) Z + U)                       (clamp singular values, closed form)
    U ← U + α F(X) + (1−α) Z_old − Z

The X step's matrix is Bᵀ diag(a) B on the free vertices (the cotangent Laplacian): it does
not depend on ρ, so it is factored (sparse LU) once per set of grasped vertices and cached,
and ρ can grow for free. ρ starts small (the energy settles in a few dozen iterations) and then
grows geometrically, which drives the primal residual, and so the strain overshoot of X, to zero
(increasing-penalty ADMM). A configuration is returned only after ``certify`` checks it
(σ_max ≤ σ + 0.001, grippers where they are); a grasp the cloth cannot reach ends in
SimulationDidNotConverge.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import SuperLU, splu

from .simulation import STRETCH_TOLERANCE, Grasp, SimulationResult, certify
from .strain import SIGMA, StrainOperator, largest_gram_eigenvalues, project_rows


@dataclass(frozen=True)
class AdmmSchedule:
    """Penalty schedule (tuned on garment meshes of 200–700 triangles against the SDP)."""

    rho: float = 0.5
    grow_after: int = 20
    grow_every: int = 5
    growth: float = 1.3
    max_rho: float = 1e4
    relaxation: float = 1.7
    check_every: int = 5
    max_iterations: int = 600


@dataclass(frozen=True)
class _Factor:
    free: np.ndarray
    factorization: SuperLU  # of (Bᵀ W B)_ff, the Laplacian on the free vertices
    Bt_free: sp.csr_matrix
    Bt_free_T_w: sp.csr_matrix
    Bt_held: np.ndarray
    gravity: np.ndarray     # (Bᵀ W B)_ff⁻¹ γ e_z


class FastSolver:
    """ADMM on the strain-limited problem; ``solve`` accepts a warm start (N×3)."""

    name = "admm (pre-factored, warm-started)"

    def __init__(self, operator: StrainOperator, rest: np.ndarray, sigma: float = SIGMA,
                 schedule: AdmmSchedule | None = None) -> None:
        self.operator = operator
        self.sigma = sigma
        self.schedule = schedule or AdmmSchedule()
        self._rest = np.asarray(rest, dtype=float)
        m = operator.n_faces
        # Rows reordered so that the first E rows are the first rows of every F_eᵀ and the
        # next E the second rows: the projection then reads two contiguous blocks.
        order = np.concatenate([2 * np.arange(m), 2 * np.arange(m) + 1])
        self._Bt = operator.Bt[order].tocsc()
        self._w = np.tile(operator.areas / operator.areas.mean(), 2)[:, None]
        self._laplacian = (self._Bt.T @ sp.diags(self._w[:, 0]) @ self._Bt).toarray()
        # Σz grows with the vertex count and so does the tension it causes; scaling it keeps
        # one ρ schedule right for coarse and fine meshes.
        self._gamma = 1.0 / np.sqrt(operator.n_vertices / 200.0)
        self._factors: OrderedDict[tuple[int, ...], _Factor] = OrderedDict()

    def _factor(self, held: tuple[int, ...]) -> _Factor:
        if held in self._factors:
            self._factors.move_to_end(held)
            return self._factors[held]
        free = np.setdiff1d(np.arange(self.operator.n_vertices), held)
        # SuperLU, not a dense inverse: a dense product calls the multithreaded BLAS, whose
        # threads wake for a matrix this small and spin between calls, which on a busy
        # machine costs more than the whole solve.
        factorization = splu(sp.csc_matrix(self._laplacian[np.ix_(free, free)]))
        Bt_free = self._Bt[:, free].tocsr()
        gravity = np.zeros((len(free), 3))
        gravity[:, 2] = self._gamma
        factor = _Factor(free, factorization, Bt_free,
                         (Bt_free.T @ sp.diags(self._w[:, 0])).tocsr(),
                         self._Bt[:, list(held)].toarray(), factorization.solve(gravity))
        self._factors[held] = factor
        if len(self._factors) > 256:
            self._factors.popitem(last=False)
        return factor

    def solve(self, grasp: Grasp, warm_start: np.ndarray | None = None) -> SimulationResult:
        s, sigma, m = self.schedule, self.sigma, self.operator.n_faces
        factor = self._factor(grasp.vertices)
        X = self.initial(grasp) if warm_start is None else np.array(warm_start, dtype=float)
        X[list(grasp.vertices)] = grasp.positions
        held_part = factor.Bt_held @ grasp.positions
        Y = factor.Bt_free @ X[factor.free] + held_part
        Z = _project(Y, m, sigma)
        U = np.zeros_like(Z)
        # A warm start is already near the optimum: stiffer from the start, checked sooner.
        warm = warm_start is not None
        rho, alpha = (s.rho * 4 if warm else s.rho), s.relaxation
        first_check = 2 * s.check_every if warm else 6 * s.check_every
        iteration = 0
        Xf = X[factor.free]
        target = np.empty_like(Z)      # buffers: the loop allocates as little as it can
        relaxed = np.empty_like(Z)
        for iteration in range(1, s.max_iterations + 1):
            if iteration > s.grow_after and iteration % s.grow_every == 0 and rho < s.max_rho:
                rho *= s.growth
                U /= s.growth
            np.subtract(Z, U, out=target)
            target -= held_part
            Xf = factor.factorization.solve(factor.Bt_free_T_w @ target)
            Xf -= factor.gravity / rho
            Y = factor.Bt_free @ Xf
            Y += held_part
            np.multiply(Y, alpha, out=relaxed)
            relaxed += (1 - alpha) * Z
            np.add(relaxed, U, out=target)
            Z = _project(target, m, sigma)
            U += relaxed
            U -= Z
            if iteration % s.check_every == 0 and iteration >= first_check:
                stretch = float(np.sqrt(largest_gram_eigenvalues(
                    np.stack([Y[:m], Y[m:]], axis=1)).max()))
                if stretch <= sigma + 0.8 * STRETCH_TOLERANCE:
                    break
        X[factor.free] = Xf
        return certify(X, grasp, self.operator, self.name, iteration, sigma)

    def initial(self, grasp: Grasp) -> np.ndarray:
        """The rest shape hung straight below the first gripper (a cheap cold start)."""
        anchor = self._rest[grasp.vertices[0]]
        X = np.empty_like(self._rest)
        X[:, 0] = grasp.positions[0, 0]
        X[:, 1] = grasp.positions[0, 1]
        X[:, 2] = grasp.positions[0, 2] - np.linalg.norm(self._rest - anchor, axis=1)
        return X


def _project(Y: np.ndarray, m: int, sigma: float) -> np.ndarray:
    out = np.empty_like(Y)
    project_rows(Y[:m], Y[m:], sigma, out[:m], out[m:])
    return out
