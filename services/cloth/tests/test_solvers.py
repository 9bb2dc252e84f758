# ruff: noqa: F811
"""Both solvers of the convex cloth model on small meshes: they agree (energy within 0.5%),
respect the strain limit (σ_max ≤ σ + 0.001), hang a one-point grasp as a vertical line and
refuse a grasp the cloth cannot reach."""

import numpy as np
import pytest
from brass_cloth.admm_solver import FastSolver
from brass_cloth.errors import ClothInputError, SimulationDidNotConverge
from brass_cloth.library import gripper_positions
from brass_cloth.sdp_solver import ReferenceSolver
from brass_cloth.simulation import make_grasp
from brass_cloth.strain import SIGMA, project_strain, strain_operator
from cloth_test_articles import towel  # noqa: F401 (pytest fixtures: parameters below share their names)


@pytest.fixture(scope="module")
def solvers(towel):
    operator = strain_operator(towel.mesh.vertices, towel.mesh.faces)
    return operator, ReferenceSolver(operator), FastSolver(operator, towel.mesh.vertices)


def test_projection_matches_clamping_the_singular_values():
    rng = np.random.default_rng(0)
    for columns in (3, 1):
        F = rng.normal(size=(200, 2, columns)) * rng.uniform(0, 3, size=(200, 1, 1))
        U, S, Vt = np.linalg.svd(F, full_matrices=False)
        expected = U @ (np.minimum(S, SIGMA)[..., None] * Vt)
        assert np.abs(project_strain(F, SIGMA) - expected).max() < 1e-12


def test_rest_and_rigidly_moved_meshes_have_unit_stretch(towel):
    operator = strain_operator(towel.mesh.vertices, towel.mesh.faces)
    assert operator.max_singular_values(towel.mesh.vertices) == pytest.approx(1.0)
    c, s = np.cos(0.7), np.sin(0.7)
    rotated = towel.mesh.vertices @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]).T
    assert operator.max_singular_values(rotated + 3.0) == pytest.approx(1.0)


def _pair(towel, k=0):
    rng = np.random.default_rng(k)
    n = towel.mesh.n_vertices
    a, b = (int(v) for v in rng.choice(np.flatnonzero(towel.mesh.rim), 2, replace=False))
    separation = 0.8 * float(np.linalg.norm(towel.mesh.vertices[a] - towel.mesh.vertices[b]))
    return make_grasp([a, b], gripper_positions(separation), n)


@pytest.mark.parametrize("k", [0, 1])
def test_fast_solver_matches_the_sdp_on_two_point_grasps(solvers, towel, k):
    _, reference, fast = solvers
    grasp = _pair(towel, k)
    exact, quick = reference.solve(grasp), fast.solve(grasp)
    assert exact.max_stretch <= SIGMA + 1e-3 and quick.max_stretch <= SIGMA + 1e-3
    assert abs(quick.energy - exact.energy) <= 0.005 * exact.energy
    assert np.allclose(quick.positions[list(grasp.vertices)], grasp.positions)


def test_one_point_grasp_hangs_as_a_vertical_line(solvers, towel):
    _, reference, fast = solvers
    n = towel.mesh.n_vertices
    corner = towel.landmarks["corner_top_left"]
    grasp = make_grasp([corner], np.zeros((1, 3)), n)
    exact, quick = reference.solve(grasp), fast.solve(grasp)
    assert abs(quick.energy - exact.energy) <= 0.005 * exact.energy
    # The lowest point hangs σ times its geodesic distance below the grasp.
    depth = -exact.positions[:, 2]
    assert depth.max() == pytest.approx(SIGMA * towel.geodesics[corner].max(), rel=0.03)
    assert np.argmax(depth) == np.argmax(towel.geodesics[corner]) or \
        towel.geodesics[corner, np.argmax(depth)] > 0.97 * towel.geodesics[corner].max()


def test_warm_start_converges_in_fewer_iterations(solvers, towel):
    _, _, fast = solvers
    grasp = _pair(towel, 3)
    cold = fast.solve(grasp)
    warm = fast.solve(grasp, warm_start=cold.positions)
    assert warm.iterations < cold.iterations
    assert warm.energy == pytest.approx(cold.energy, rel=0.005)


def test_a_grasp_the_cloth_cannot_reach_does_not_converge(solvers, towel):
    _, reference, fast = solvers
    a, b = towel.configurations["top_corners"]
    too_far = 2.0 * SIGMA * towel.geodesics[a, b]
    grasp = make_grasp([a, b], gripper_positions(too_far), towel.mesh.n_vertices)
    with pytest.raises(SimulationDidNotConverge, match="did not converge|infeasible"):
        fast.solve(grasp)
    with pytest.raises(SimulationDidNotConverge, match="infeasible"):
        reference.solve(grasp)


def test_grasps_are_checked():
    with pytest.raises(ClothInputError, match="vertex 12 is out of range; the mesh has 10"):
        make_grasp([3, 12], np.zeros((2, 3)), 10, "grasp_vertices")
    with pytest.raises(ClothInputError, match="both grippers hold vertex 3"):
        make_grasp([3, 3], np.zeros((2, 3)), 10)
    with pytest.raises(ClothInputError, match="2 finite gripper positions"):
        make_grasp([3, 4], np.array([[0, 0, np.nan], [0, 0, 0]]), 10)
