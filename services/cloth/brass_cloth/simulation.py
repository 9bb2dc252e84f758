"""What a simulation is asked and what it answers, shared by both solvers (section 3.2.3 of
the source): minimise U(X) = Σ zᵢ subject to the grasped vertices fixed at the gripper
positions and every triangle's deformation gradient having max singular value ≤ σ.

Energies are reported as Σ (z_grasp − zᵢ) (z_grasp the highest gripper), the depth the cloth
hangs below its grippers, so larger is lower and the gap between solvers is relative to a
positive number.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .errors import ClothInputError, SimulationDidNotConverge
from .strain import SIGMA, StrainOperator

#: Tolerance on σ_max of a certified configuration (the issue's σ + 0.001).
STRETCH_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Grasp:
    """Mesh vertices held and where their grippers are (k×3, k = 1 or 2)."""

    vertices: tuple[int, ...]
    positions: np.ndarray

    @property
    def z_top(self) -> float:
        return float(self.positions[:, 2].max())


def make_grasp(vertices: tuple[int, ...] | list[int], positions: np.ndarray, n_vertices: int,
               where: str = "grasp") -> Grasp:
    """A checked grasp: one or two distinct in-range vertices with finite positions."""
    held = tuple(int(v) for v in vertices)
    pos = np.asarray(positions, dtype=float).reshape(-1, 3) if np.size(positions) else \
        np.zeros((0, 3))
    if len(held) not in (1, 2):
        raise ClothInputError(f"input {where!r}: hold one or two vertices, got {len(held)}")
    for v in held:
        if not 0 <= v < n_vertices:
            raise ClothInputError(f"input {where!r}: vertex {v} is out of range; the mesh has "
                                  f"{n_vertices} vertices (0..{n_vertices - 1})")
    if len(set(held)) != len(held):
        raise ClothInputError(f"input {where!r}: both grippers hold vertex {held[0]}")
    if pos.shape != (len(held), 3) or not np.isfinite(pos).all():
        raise ClothInputError(f"input {where!r}: expected {len(held)} finite gripper positions"
                              f" (x, y, z), got shape {pos.shape}")
    return Grasp(held, pos)


@dataclass(frozen=True)
class SimulationResult:
    positions: np.ndarray
    energy: float
    max_stretch: float
    iterations: int
    solver: str


class ClothSolver(Protocol):
    name: str

    def solve(self, grasp: Grasp, warm_start: np.ndarray | None = None) -> SimulationResult:
        ...


def energy(positions: np.ndarray, grasp: Grasp) -> float:
    return float((grasp.z_top - positions[:, 2]).sum())


def certify(positions: np.ndarray, grasp: Grasp, operator: StrainOperator, solver: str,
            iterations: int, sigma: float = SIGMA) -> SimulationResult:
    """The result, once the configuration is checked: grasped vertices where their grippers
    are and every triangle within σ + tolerance. Otherwise the simulation did not converge."""
    if not np.isfinite(positions).all():
        raise SimulationDidNotConverge(f"{solver}: grasp {list(grasp.vertices)} gave a "
                                       "non-finite configuration")
    stretch = float(operator.max_singular_values(positions).max())
    held = positions[list(grasp.vertices)]
    offset = float(np.abs(held - grasp.positions).max())
    if stretch > sigma + STRETCH_TOLERANCE or offset > 1e-6:
        raise SimulationDidNotConverge(
            f"{solver}: grasp {list(grasp.vertices)} at "
            f"{np.round(grasp.positions, 4).tolist()} did not converge to a feasible "
            f"configuration after {iterations} iterations (max singular value {stretch:.4f} > "
            f"{sigma + STRETCH_TOLERANCE:.4f}); the grippers may be farther apart than the "
            "cloth between them can stretch")
    return SimulationResult(positions, energy(positions, grasp), stretch, iterations, solver)
