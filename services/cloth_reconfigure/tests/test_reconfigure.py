"""The planner, the grasp-point location and the reconfiguration service on a small
article dataset (towel and skirt), attached as a worker attaches the mapped dataset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from brass_cloth.contour import configuration_contour
from brass_cloth.errors import ClothInputError
from brass_cloth.library import two_point_configuration
from brass_cloth.sample_library import write_sample_library
from brass_cloth_reconfigure.planner import GraspabilityThresholds, graspable, plan_regrasps
from brass_cloth_reconfigure.service import ClothReconfigure

from brass import Mesh, ValidationError
from brass._resources import DataResource


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    root = tmp_path_factory.mktemp("articles")
    return root, write_sample_library(root)


@pytest.fixture(scope="module")
def service(library) -> ClothReconfigure:
    root, _ = library
    instance = ClothReconfigure()
    instance.data_resources["articles"] = DataResource("articles", "test/articles", 1, root)
    instance.load_articles()
    return instance


def test_a_vertex_folded_onto_a_far_one_is_not_graspable():
    # A strip of 5 points 10 cm apart; the end is folded back onto the middle.
    geodesics = np.abs(np.subtract.outer(np.arange(5), np.arange(5))) * 0.10
    positions = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0], [0.2, 0, 0.01]])
    ok = graspable(geodesics, positions, GraspabilityThresholds(geodesic=0.15, euclidean=0.03))
    assert ok.tolist() == [True, True, False, True, False]


def test_dijkstra_finds_the_fewest_regrasps():
    geodesics = np.ones((4, 4)) - np.eye(4)
    apart = np.arange(12, dtype=float).reshape(4, 3)
    folded = apart.copy()
    folded[3] = folded[1]            # held by (0, 1), vertex 3 lies on vertex 1
    configurations = {(0, 1): folded, (0, 2): apart}
    thresholds = GraspabilityThresholds(geodesic=0.5, euclidean=0.1)
    plan = plan_regrasps((0, 1), (2, 3), [(0, 2), (1, 0)], configurations.get, geodesics,
                         thresholds)
    assert plan.states == [(0, 1), (0, 2), (2, 3)]
    with pytest.raises(ClothInputError, match="no sequence of regrasps reaches"):
        plan_regrasps((0, 1), (2, 3), [(1, 0)], configurations.get, geodesics, thresholds)


def test_plans_reach_the_desired_configuration(library, service):
    _, records = library
    for record in records:
        start = tuple(int(v) for v in record.pairs.pairs[0])
        states, separations = service.plan(record.name, list(start), "")
        goal = record.configurations[record.default_configuration]
        assert tuple(states[0].astype(int)) == start
        assert set(states[-1].astype(int)) == set(goal)
        assert len(separations) == len(states) and (separations > 0).all()


def test_grasp_points_follow_the_alignment_to_the_observed_contour(library, service):
    _, records = library
    towel = records[0]
    current = tuple(int(v) for v in towel.pairs.pairs[0])
    separation = float(towel.pairs.separations[0])
    positions = two_point_configuration(towel, *current, separation,
                                        service.library.solver_of(towel))
    goal = towel.configurations["top_corners"]
    # The robot sees the simulated silhouette shifted by 2 cm.
    seen = configuration_contour(positions, towel.mesh.faces,
                                 np.array([separation / 2, 0])) + [0.02, 0.0]
    points, _ = service.grasp_points(towel.name, list(current), separation, list(goal),
                                           seen)
    expected = positions[list(goal)][:, 1:3] + [0.02, 0.0]
    assert points.shape == (2, 3)
    assert np.linalg.norm(points[:, :2] - expected, axis=1).max() < 0.04


@pytest.mark.parametrize("call, message", [
    (lambda s: s.plan("sock", [0, 1], ""), "input 'article': 'sock' is not in the article"),
    (lambda s: s.plan("small_towel", [0, 999], ""), "input 'grasp_state': vertex 999 is out "
                                                    "of range"),
    (lambda s: s.plan("small_towel", [0], ""), r"input 'grasp_state': expected \[left"),
    (lambda s: s.plan("small_towel", [0, 1], "sleeves"), "input 'desired':.*not 'sleeves'"),
    (lambda s: s.grasp_points("small_towel", [0, 1], 0.2, [2, 3], np.zeros((4, 2))),
     "input 'contour': a contour needs at least 10 points"),
])
def test_bad_inputs_are_422s_naming_the_input(service, call, message):
    with pytest.raises(ValidationError, match=message) as info:
        call(service)
    assert info.value.status == 422


def _strip():
    u, v = np.meshgrid(np.linspace(0, 0.3, 4), np.linspace(0, 0.2, 3))
    vertices = np.column_stack([u.ravel(), v.ravel(), np.zeros(12)])
    faces = []
    for r in range(2):
        for c in range(3):
            a = r * 4 + c
            faces += [[a, a + 1, a + 5], [a, a + 5, a + 4]]
    return vertices, np.array(faces)


def test_simulate_runs_either_solver_on_a_user_mesh(service):
    vertices, faces = _strip()
    grippers = np.array([[0, 0.12, 0], [0, -0.12, 0]])
    outputs = {name: service.simulate(Mesh(vertices=vertices, faces=faces), [8, 11], grippers,
                                      name) for name in ("fast", "reference")}
    fast, reference = outputs["fast"], outputs["reference"]
    assert abs(fast[1] - reference[1]) <= 0.005 * reference[1]
    assert fast[2] <= 1.031 and reference[2] <= 1.031
    assert np.allclose(fast[0].vertices[[8, 11]], grippers)


def test_simulate_refuses_bad_meshes_grasps_and_infeasible_grippers(service):
    vertices, faces = _strip()
    mesh = Mesh(vertices=vertices, faces=faces)
    bowtie = Mesh(vertices=np.vstack([vertices, [[0.5, 0.5, 0.0], [0.6, 0.5, 0.0]]]),
                  faces=np.vstack([faces, [[0, 12, 13]]]))
    with pytest.raises(ClothInputError, match="input 'mesh': vertex 0 joins several sheets"):
        service.simulate(bowtie, [0, 1], np.zeros((2, 3)), "fast")
    with pytest.raises(ClothInputError, match="input 'grasp_vertices': vertex 40 is out of "
                                              "range; the mesh has 12 vertices"):
        service.simulate(mesh, [0, 40], np.zeros((2, 3)), "fast")
    with pytest.raises(ValidationError, match="did not converge"):
        service.simulate(mesh, [8, 11], np.array([[0, 0.5, 0], [0, -0.5, 0]]), "fast")
    with pytest.raises(ValidationError, match="input 'solver'"):
        service.simulate(mesh, [8, 11], np.zeros((2, 3)) + [[0, 0.1, 0], [0, 0, 0]], "scs")
