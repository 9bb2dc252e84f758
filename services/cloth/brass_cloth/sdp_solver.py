"""The reference simulator: the source's SDP (section 3.2.3, equation 3.1), solved with
cvxpy and Clarabel instead of SDPA.

``σ_max(F_e) ≤ σ`` on each 3×2 affine block is one 5×5 PSD cone, equation 3.1's LMI. The
problem is compiled once per mesh with the grasp as DPP parameters (a 2×N selection matrix
and the 2×3 gripper positions), so every later grasp only re-solves. This is the ground
truth the fast solver is measured against.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from .errors import SimulationDidNotConverge
from .simulation import Grasp, SimulationResult, certify
from .strain import SIGMA, StrainOperator


class ReferenceSolver:
    """cvxpy + Clarabel; the first solve compiles (about a second for 300 triangles)."""

    name = "sdp (cvxpy+clarabel)"

    def __init__(self, operator: StrainOperator, sigma: float = SIGMA) -> None:
        self.operator = operator
        self.sigma = sigma
        n = operator.n_vertices
        self._x = cp.Variable((n, 3))
        self._select = cp.Parameter((2, n))
        self._targets = cp.Parameter((2, 3))
        gradients = operator.Bt @ self._x
        constraints = [self._select @ self._x == self._targets]
        constraints += [cp.sigma_max(gradients[2 * e:2 * e + 2, :]) <= sigma
                        for e in range(operator.n_faces)]
        self._problem = cp.Problem(cp.Minimize(cp.sum(self._x[:, 2])), constraints)

    def solve(self, grasp: Grasp, warm_start: np.ndarray | None = None) -> SimulationResult:
        select = np.zeros((2, self.operator.n_vertices))
        targets = np.zeros((2, 3))
        for row, (vertex, position) in enumerate(zip(grasp.vertices, grasp.positions)):
            select[row, vertex] = 1.0
            targets[row] = position
        self._select.value = select
        self._targets.value = targets
        try:
            self._problem.solve(solver=cp.CLARABEL)
        except cp.SolverError as exc:
            raise SimulationDidNotConverge(f"{self.name}: grasp {list(grasp.vertices)}: "
                                           f"{exc}") from None
        # "optimal_inaccurate" is accepted only if certify() then finds the configuration
        # feasible; anything else is a failure.
        if self._problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or \
                self._x.value is None:
            raise SimulationDidNotConverge(
                f"{self.name}: grasp {list(grasp.vertices)} at "
                f"{np.round(grasp.positions, 4).tolist()} is {self._problem.status}: the "
                "grippers may be farther apart than the cloth between them can stretch")
        positions = np.array(self._x.value)
        positions[list(grasp.vertices)] = grasp.positions
        iterations = int(self._problem.solver_stats.num_iters or 0)
        return certify(positions, grasp, self.operator, self.name, iterations, self.sigma)
