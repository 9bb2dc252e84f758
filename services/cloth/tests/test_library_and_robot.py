# ruff: noqa: F811
import numpy as np
import pytest
from brass_cloth.errors import ClothInputError
from brass_cloth.library import (
    fast_solver,
    precompute,
    read_article,
    read_params,
    two_point_configuration,
    write_library,
)
from brass_cloth.params import HmmParameters
from brass_cloth.robot import SimulatedRobot
from brass_cloth.strain import SIGMA, strain_operator
from brass_cloth.transitions import lowest_point_transitions
from brass_cloth.xpbd import XpbdCloth
from cloth_test_articles import towel  # noqa: F401 (pytest fixtures: parameters below share their names)


@pytest.fixture(scope="module")
def record(towel):
    return precompute(towel, fast_solver(towel), HmmParameters())


def test_heights_are_depths_below_the_held_vertex(record, towel):
    assert np.allclose(np.diag(record.heights), 0.0, atol=1e-6)
    assert (record.heights >= 0).all()
    # No point hangs lower than σ × its geodesic distance allows.
    assert (record.heights <= SIGMA * towel.geodesics * 1.05 + 1e-3).all()
    assert record.hang_lengths.max() == pytest.approx(SIGMA * towel.geodesics.max(), rel=0.05)


def test_transitions_favour_the_lowest_points(record):
    T = lowest_point_transitions(record.heights, lam=40.0)
    assert np.allclose(T.sum(axis=1), 1.0)
    assert np.allclose(np.diag(T), 0.0)
    i = 0
    assert np.argmax(T[i]) == np.argmax(record.heights[i])


def test_cached_pairs_are_feasible_and_round_trip_through_the_dataset(record, tmp_path):
    assert len(record.pairs.pairs) > 0
    operator = strain_operator(record.mesh.vertices, record.mesh.faces)
    for positions in record.pairs.positions[:5]:
        assert operator.max_singular_values(positions).max() <= SIGMA + 1e-3
    params = HmmParameters(lam=25.0)
    write_library(tmp_path, [record], params)
    back = read_article(tmp_path, record.name)
    assert read_params(tmp_path) == params
    assert np.allclose(back.heights, record.heights, atol=1e-5)
    assert back.configurations == record.configurations
    left, right = (int(v) for v in record.pairs.pairs[0])
    sep = float(record.pairs.separations[0])
    solver = fast_solver(back)
    same = two_point_configuration(back, left, right, sep, solver)
    mirrored = two_point_configuration(back, right, left, sep, solver)
    # Either the mirror image of the cached pair, or the swapped pair's own simulation.
    assert np.allclose(mirrored[:, 1], -same[:, 1], atol=5e-3)
    assert np.allclose(mirrored[:, 2], same[:, 2], atol=5e-3)


def test_reading_an_unknown_article_names_what_exists(record, tmp_path):
    write_library(tmp_path, [record], HmmParameters())
    with pytest.raises(ClothInputError,
                       match=r"'sock' is not in the article dataset; it holds \['towel'\]"):
        read_article(tmp_path, "sock")


def test_xpbd_hangs_the_cloth_nearly_inextensibly(towel):
    cloth = XpbdCloth(towel.mesh)
    corner = towel.landmarks["corner_top_left"]
    x = cloth.settle(towel.mesh.vertices - towel.mesh.vertices[corner], {corner: np.zeros(3)},
                     1.5)
    lengths = np.linalg.norm(x[cloth.pairs[:, 0]] - x[cloth.pairs[:, 1]], axis=1)
    edges = cloth.rest_lengths > 0
    stretch = lengths[edges] / cloth.rest_lengths[edges]
    assert np.median(stretch) < 1.02 and x[:, 2].min() < -0.8 * towel.geodesics[corner].max()


def test_the_simulated_robot_runs_the_disambiguation_protocol(towel):
    robot = SimulatedRobot(towel.mesh, np.random.default_rng(4))
    run = robot.disambiguation_run(transfers=1)
    assert len(run.heights) == 2 and all(h > 0.1 for h in run.heights)
    assert run.held[0] != run.held[1] and len(run.history) == 3
    assert run.contour.shape[1] == 2 and len(run.contour) > 50
    # The contour spans the grippers' separation.
    assert np.ptp(run.contour[:, 0]) > 0.9 * run.separation


def test_build_library_cli_writes_a_dataset_and_refuses_bad_dimensions(tmp_path, capsys):
    from brass_cloth.build_library import main

    assert main([str(tmp_path), "--article", "rag", "towel", "0.2", "0.25", "0.02"]) == 0
    assert read_article(tmp_path, "rag").mesh.n_faces > 20
    assert main([str(tmp_path / "x"), "--article", "rag", "towel", "0.2", "-1", "0.02"]) == 2
    assert "height must be > 0" in capsys.readouterr().err
