"""The Brass wrapper of ``planner`` and ``grasp_points``: brass/cloth_reconfigure.

Articles and their cached two-point simulations come from the mapped ``articles`` dataset
(the same one brass/cloth_disambiguation reads); ``simulate`` runs the convex cloth
simulator on any mesh a caller sends.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from brass_cloth.admm_solver import FastSolver
from brass_cloth.contour import check_contour
from brass_cloth.errors import SimulationDidNotConverge
from brass_cloth.library import ArticleLibrary, ArticleRecord, two_point_configuration
from brass_cloth.mesh import check_manifold
from brass_cloth.simulation import ClothSolver, make_grasp
from brass_cloth.strain import strain_operator

from brass import (
    Float,
    Int,
    Matrix,
    Mesh,
    Service,
    String,
    ValidationError,
    Vector,
    data_resource,
    input,
    output,
    startup,
)

from .grasp_points import locate_grasp_points
from .planner import GraspabilityThresholds, Pair, plan_regrasps

MAX_SIMULATED_VERTICES = 2000


def grasp_pair(value: list[int], record: ArticleRecord, where: str) -> Pair:
    if len(value) != 2:
        raise ValidationError(f"input {where!r}: expected [left vertex, right vertex], got "
                              f"{value}")
    make_grasp(value, np.zeros((2, 3)), record.mesh.n_vertices, where)
    return int(value[0]), int(value[1])


@data_resource("articles", type="binary",
               doc="article dataset (brass_cloth.library), as for brass/cloth_disambiguation")
class ClothReconfigure(Service):
    """Bring a held clothing article into a desired configuration (Cusumano-Towner et al.,
    ICRA 2011, section 3.2.4): plan regrasps over the graspability graph and locate the
    grasp points on the observed contour by following the DTW alignment."""

    version = "1.0.0"

    @startup
    def load_articles(self) -> None:
        self.library = ArticleLibrary.read(
            Path(self.data_resources["articles"].get_file_path_for("/")))
        self.thresholds = GraspabilityThresholds()

    def _record(self, article: str) -> ArticleRecord:
        return self.library.get(article)

    def _separation(self, record: ArticleRecord, pair: Pair) -> float:
        """The separation a state is held at: the cached one, else the protocol's for a
        pair where one point hangs lowest below the other."""
        for a, b in (pair, pair[::-1]):
            k = record.pairs.find(a, b)
            if k is not None:
                return float(record.pairs.separations[k])
        depth = max(record.heights[pair[0], pair[1]], record.heights[pair[1], pair[0]])
        return float(self.library.params.separation_ratio * depth)

    def _configuration(self, record: ArticleRecord, pair: Pair,
                       separation: float) -> np.ndarray | None:
        try:
            return two_point_configuration(record, pair[0], pair[1], separation,
                                           self.library.solver_of(record))
        except SimulationDidNotConverge:
            return None

    @input(String, "article", "name of an article in the 'articles' dataset")
    @input(Int[...], "grasp_state", "[left vertex, right vertex] now held (from "
           "brass/cloth_disambiguation)")
    @input(String, "desired", "a configuration of the article (e.g. 'shoulders', 'hips'), or "
           "'' for its type's default")
    @output(Matrix, "grasp_states", "K×2 (left, right) from the current state to the desired")
    @output(Vector, "separations", "gripper separation (m) to hold each state at")
    def plan(self, article: str, grasp_state: list[int],
             desired: str) -> tuple[np.ndarray, np.ndarray]:
        """The fewest regrasps from the current grasp state to the desired configuration."""
        record = self._record(article)
        start = grasp_pair(grasp_state, record, "grasp_state")
        name = desired or record.default_configuration
        if name not in record.configurations:
            raise ValidationError(f"input 'desired': {article!r} has configurations "
                                  f"{sorted(record.configurations)}, not {desired!r}")
        goal = record.configurations[name]
        cached = [(int(a), int(b)) for a, b in record.pairs.pairs]
        landmarks = sorted(set(record.landmarks.values()))
        nodes = cached + [(b, a) for a, b in cached] + [
            (p, q) for p in landmarks for q in landmarks if p != q]
        result = plan_regrasps(
            start, goal, nodes,
            lambda pair: self._configuration(record, pair, self._separation(record, pair)),
            record.geodesics, self.thresholds)
        separations = [self._separation(record, s) for s in result.states[:-1]]
        end = result.states[-1]
        separations.append(float(self.library.params.separation_ratio * record.geodesics[end]))
        return (np.array(result.states, dtype=float).reshape(-1, 2), np.array(separations))

    @input(String, "article", "name of an article in the 'articles' dataset")
    @input(Int[...], "grasp_state", "[left, right] vertices held when the cloth was laid down")
    @input(Float, "separation", "gripper separation (m) it was held at; 0 for the plan's")
    @input(Int[...], "next_grasp_state", "[left, right] vertices to grasp next")
    @input(Matrix, "contour", "observed contour of the cloth on the table, K×2 metres in the "
           "frame of the grippers that laid it down (u along them, left at +s/2)")
    @output(Matrix, "points", "2×3 grasp points (u, v, 0) for the left and right gripper")
    @output(Int[...], "contour_indices", "their indices in the resampled observed contour")
    def grasp_points(self, article: str, grasp_state: list[int], separation: float,
                     next_grasp_state: list[int],
                     contour: np.ndarray) -> tuple[np.ndarray, list[int]]:
        """Where to grasp next: follow the DTW alignment of the simulated contour to the
        observed one."""
        record = self._record(article)
        current = grasp_pair(grasp_state, record, "grasp_state")
        nxt = grasp_pair(next_grasp_state, record, "next_grasp_state")
        observed = check_contour(contour, "contour")
        if not (np.isfinite(separation) and separation >= 0):
            raise ValidationError(f"input 'separation': must be ≥ 0 m, got {separation}")
        sep = separation or self._separation(record, current)
        positions = two_point_configuration(record, current[0], current[1], sep,
                                            self.library.solver_of(record))
        found = locate_grasp_points(positions, record.mesh.faces, sep, nxt, observed)
        points = np.column_stack([found.points, np.zeros(2)])
        return points, [int(i) for i in found.contour_indices]

    @input(Mesh, "mesh", "a closed or open manifold triangle mesh at rest (metres)")
    @input(Int[...], "grasp_vertices", "one or two held vertices")
    @input(Matrix, "gripper_positions", "k×3 positions of their grippers (m)")
    @input(String, "solver", "'fast' (ADMM) or 'reference' (SDP, cvxpy + Clarabel)")
    @output(Mesh, "mesh", "the minimum-energy configuration")
    @output(Float, "energy", "Σ (z_grasp − zᵢ), m")
    @output(Float, "max_stretch", "largest singular value of any deformation gradient")
    def simulate(self, mesh: Mesh, grasp_vertices: list[int], gripper_positions: np.ndarray,
                 solver: str) -> tuple[Mesh, float, float]:
        """The convex strain-limited simulator (section 3.2.3) on any mesh."""
        vertices = np.asarray(mesh.vertices, dtype=float)
        if len(vertices) > MAX_SIMULATED_VERTICES:
            raise ValidationError(f"input 'mesh': {len(vertices)} vertices; at most "
                                  f"{MAX_SIMULATED_VERTICES} are simulated (the source used "
                                  "~300 triangles)")
        check_manifold(vertices, mesh.faces, "mesh")
        grasp = make_grasp(grasp_vertices, gripper_positions, len(vertices), "grasp_vertices")
        operator = strain_operator(vertices, np.asarray(mesh.faces))
        chosen: ClothSolver
        if solver == "fast":
            chosen = FastSolver(operator, vertices)
        elif solver == "reference":
            from brass_cloth.sdp_solver import ReferenceSolver  # cvxpy: import only when used

            chosen = ReferenceSolver(operator)
        else:
            raise ValidationError(f"input 'solver': expected 'fast' or 'reference', got "
                                  f"{solver!r}")
        result = chosen.solve(grasp)
        return (Mesh(vertices=result.positions, faces=mesh.faces), result.energy,
                result.max_stretch)
