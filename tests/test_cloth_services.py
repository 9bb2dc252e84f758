"""The two bundled cloth services through a real platform: the article dataset is pushed as
a dataset and mapped per connection; a simulated robot's observations are disambiguated,
the reconfiguration is planned and its grasp points located; bad inputs are 422s naming the
input over plain HTTP."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from brass_cloth.contour import configuration_contour
from brass_cloth.library import two_point_configuration
from brass_cloth.robot import SimulatedRobot
from brass_cloth.sample_library import write_sample_library

import brass
from conftest import wait_for

DISAMBIGUATION = "brass/cloth_disambiguation"
RECONFIGURE = "brass/cloth_reconfigure"


@pytest.fixture(scope="module")
def articles(platform: Any, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, list]:
    root: Path = tmp_path_factory.mktemp("cloth_articles")
    records = write_sample_library(root)
    version = platform.push_tree(root, "cloth/sample_articles")
    for service in (DISAMBIGUATION, RECONFIGURE):
        wait_for(lambda s=service: platform.live_workers(f"{s}@1.0.0"), 90,
                 what=f"the bundled {service} worker")
    return f"cloth/sample_articles@{version}", records


def test_a_robot_run_is_disambiguated_planned_and_located(platform, articles):
    dataset, records = articles
    towel = records[0]
    run = SimulatedRobot(towel.mesh, np.random.default_rng(11)).disambiguation_run()
    hmm = platform.connect(f"brass://{DISAMBIGUATION}", data_mapping={"articles": dataset})
    result = hmm.disambiguate.call(np.array(run.heights), [run.contour],
                                   ["small_towel", "small_skirt"], timeout_s=120)
    ranked, states, probabilities, belief = (result.outputs[k] for k in (
        "articles", "grasp_states", "probabilities", "belief"))
    assert ranked[0] == "small_towel"
    assert probabilities.sum() == pytest.approx(1.0)
    assert belief["small_towel"]["probability"] > 0.5
    assert result.meta["datasets"]["articles"] == int(dataset.split("@")[1])

    planner = platform.connect(f"brass://{RECONFIGURE}", data_mapping={"articles": dataset})
    start = [int(v) for v in states[0]]
    plan, separations = planner.plan("small_towel", start, "top_corners")
    assert [int(v) for v in plan[0]] == start
    assert set(int(v) for v in plan[-1]) == set(towel.configurations["top_corners"])

    if len(plan) > 1:
        # The robot lays the cloth down and sees (here: the simulated) contour.
        current = [int(v) for v in plan[0]]
        positions = two_point_configuration(towel, *current, float(separations[0]),
                                            _solver(towel))
        seen = configuration_contour(positions, towel.mesh.faces,
                                     np.array([separations[0] / 2, 0.0]))
        points, indices = planner.grasp_points("small_towel", current, float(separations[0]),
                                               [int(v) for v in plan[1]], seen)
        assert points.shape == (2, 3) and len(indices) == 2


def _solver(record):
    from brass_cloth.library import fast_solver

    return fast_solver(record)


def test_bad_inputs_are_422s_naming_the_input(platform, articles):
    dataset, _ = articles
    square = [[0.2 * np.cos(t), 0.2 * np.sin(t)] for t in np.linspace(0, 6, 30)]
    cases = [
        (DISAMBIGUATION, "disambiguate", {"heights": [0.4], "contours": [square],
                                          "candidate_articles": []},
         "input 'candidate_articles': the candidate set is empty"),
        (DISAMBIGUATION, "disambiguate", {"heights": [0.4], "contours": [square[:6]],
                                          "candidate_articles": ["small_towel"]},
         "input 'contours[0]': a contour needs at least 10 points"),
        (DISAMBIGUATION, "generate_article", {"clothing_type": "pants",
                                              "dimensions": [0.4, -1.0, 0.7], "max_area": 0.0},
         "input 'dimensions': length must be > 0"),
        (RECONFIGURE, "plan", {"article": "small_towel", "grasp_state": [0, 5000],
                               "desired": ""},
         "input 'grasp_state': vertex 5000 is out of range"),
        (RECONFIGURE, "simulate", {"mesh": {"vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0],
                                                         [-1, 0, 0], [0, -1, 0]],
                                            "faces": [[0, 1, 2], [0, 3, 4]]},
                                   "grasp_vertices": [1], "gripper_positions": [[0, 0, 0]],
                                   "solver": "fast"},
         "input 'mesh': vertex 0 joins several sheets"),
    ]
    with platform.http() as http:
        for service, method, inputs, message in cases:
            response = http.post(f"/v1/services/{service}/latest/{method}",
                                 json={"inputs": inputs, "data_mapping": {"articles": dataset}})
            assert response.status_code == 422, (method, response.text)
            assert message in response.json()["error"]["message"], response.text


def test_the_client_rebuilds_validation_errors(platform, articles):
    dataset, _ = articles
    hmm = platform.connect(f"brass://{DISAMBIGUATION}", data_mapping={"articles": dataset})
    with pytest.raises(brass.ValidationError, match="not in the article dataset"):
        hmm.disambiguate(np.array([0.4]), [np.random.rand(20, 2)], ["sock"])
