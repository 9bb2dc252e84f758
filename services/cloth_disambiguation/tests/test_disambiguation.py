"""The disambiguation HMM and its service on a small article dataset (towel and skirt),
attached as a worker attaches the mapped dataset."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from brass_cloth.contour import configuration_contour
from brass_cloth.robot import SimulatedRobot
from brass_cloth.sample_library import write_sample_library
from brass_cloth_disambiguation.hmm import single_grasp_beliefs
from brass_cloth_disambiguation.service import ClothDisambiguation

from brass import ValidationError, build_manifest
from brass._resources import DataResource


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    root = tmp_path_factory.mktemp("articles")
    return root, write_sample_library(root)


@pytest.fixture(scope="module")
def service(library) -> ClothDisambiguation:
    root, _ = library
    instance = ClothDisambiguation()
    instance.data_resources["articles"] = DataResource("articles", "test/articles", 1, root)
    instance.load_articles()
    return instance


def test_prior_is_uniform_per_article_and_heights_shift_the_belief(library, service):
    _, records = library
    params = service.library.params
    # With an uninformative height model the belief stays the prior: 1/(N_a |A|) per vertex.
    vague = single_grasp_beliefs(records, np.array([0.30]), replace(params, sigma_h=1e6))
    for record in records:
        b = np.exp(vague[record.name] - vague[record.name].max())
        assert np.allclose(b, 1.0)
    towel, skirt = records
    # A height only the towel reaches makes the towel far more likely.
    tall = float(towel.hang_lengths.max())
    assert tall > skirt.hang_lengths.max() + 3 * params.sigma_h
    b = single_grasp_beliefs(records, np.array([tall]), params)
    assert np.exp(b["small_towel"]).sum() > 100 * np.exp(b["small_skirt"]).sum()


@pytest.mark.parametrize("seed", [0, 1])
def test_robot_runs_are_identified_with_their_article(library, service, seed):
    _, records = library
    rng = np.random.default_rng(seed)
    for record in records:
        robot = SimulatedRobot(record.mesh, rng)
        run = robot.disambiguation_run(transfers=2)
        articles, states, probs, belief = service.disambiguate(
            np.array(run.heights), [run.contour], [r.name for r in records])
        assert articles[0] == record.name
        assert probs[0] == probs.max() and probs.sum() == pytest.approx(1.0)
        assert states.shape == (len(articles), 2)
        assert belief[record.name]["probability"] > 0.5


def test_an_exact_observation_ranks_its_own_grasp_state_near_the_top(library, service):
    _, records = library
    towel = records[0]
    k = 0
    left, right = (int(v) for v in towel.pairs.pairs[k])
    # The cached pair (lowest on the left, holder on the right) after one transfer.
    separation = float(towel.pairs.separations[k])
    height = separation / service.library.params.separation_ratio
    contour = configuration_contour(towel.pairs.positions[k], towel.mesh.faces,
                                    np.array([separation / 2, 0.0]))
    _, states, _, _ = service.disambiguate(np.array([0.3, height]), [contour], ["small_towel"])
    found = [tuple(int(v) for v in s) for s in states[:5]]
    geo = towel.geodesics
    assert any(geo[a, left] < 0.05 and geo[b, right] < 0.05 for a, b in found)


@pytest.mark.parametrize("kwargs, message", [
    ({"candidate_articles": []}, "input 'candidate_articles': the candidate set is empty"),
    ({"candidate_articles": ["sock"]}, r"\['sock'\] not in the article dataset"),
    ({"candidate_articles": ["small_towel", "small_towel"]}, "names an article twice"),
    ({"contours": [np.zeros((5, 2))]}, "input 'contours\\[0\\]': a contour needs at least 10"),
    ({"contours": [np.full((20, 2), np.nan)]}, "input 'contours\\[0\\]': point 0 is not finite"),
    ({"contours": []}, "input 'contours': give at least one"),
    ({"heights": np.array([0.3, -0.1])}, "input 'heights': heights must be finite and > 0"),
    ({"heights": np.array([])}, "input 'heights': give at least one"),
])
def test_bad_inputs_are_422s_naming_the_input(service, kwargs, message):
    square = np.array([[np.cos(t), np.sin(t)] for t in np.linspace(0, 6, 40)]) * 0.2
    inputs = {"heights": np.array([0.3]), "contours": [square],
              "candidate_articles": ["small_towel"], **kwargs}
    with pytest.raises(ValidationError, match=message) as info:
        service.disambiguate(**inputs)
    assert info.value.status == 422


def test_generate_article_meshes_a_garment_and_refuses_bad_dimensions(service):
    mesh, landmarks = service.generate_article("t_shirt", np.array([0.46, 0.62, 0.2]), 0.0)
    assert 200 <= len(mesh.faces) <= 400
    assert "shoulders" in landmarks["configurations"]
    with pytest.raises(ValidationError, match="input 'dimensions': sleeve_length must be > 0"):
        service.generate_article("t_shirt", np.array([0.46, 0.62, 0.0]), 0.0)
    with pytest.raises(ValidationError, match="unknown clothing type 'sock'"):
        service.generate_article("sock", np.array([0.1, 0.2, 0.3]), 0.0)


def test_list_and_mesh_of_articles(service):
    assert service.list_articles() == ["small_skirt", "small_towel"]
    mesh, landmarks = service.article_mesh("small_towel")
    assert len(mesh.vertices) == service.library.records["small_towel"].mesh.n_vertices
    assert "top_corners" in landmarks["configurations"]


def test_the_manifest_lists_methods_in_source_order():
    manifest = build_manifest(ClothDisambiguation, "brass", "cloth_disambiguation")
    method = manifest.methods[0]
    assert method.name == "disambiguate"
    assert [p.name for p in method.inputs] == ["heights", "contours", "candidate_articles"]
    assert [p.type for p in method.outputs] == ["String[...]", "Matrix", "Vector", "Json"]
