# ruff: noqa: F811
import numpy as np
import pytest
from brass_cloth.article import ArticleSpec, build_article
from brass_cloth.errors import SimulationDidNotConverge
from brass_cloth.evaluation import (
    TEST_SET,
    TRAINING_SET,
    grasp_within,
    size_variants,
    symmetry_maps,
    transfer_vertex,
)
from brass_cloth.library import fast_solver, precompute, two_point_configuration
from brass_cloth.outlines import ClothingType
from brass_cloth.params import HmmParameters
from brass_cloth.strain import SIGMA
from cloth_test_articles import shirt, towel  # noqa: F401 (pytest fixtures: parameters below share their names)


def test_test_set_matches_the_source_and_training_is_separate():
    kinds = [s.clothing_type for s in TEST_SET]
    assert len(TEST_SET) == 7 and len(set(kinds)) == 7
    assert not {s.name for s in TEST_SET} & {s.name for s in TRAINING_SET}
    variants = size_variants(TEST_SET[0])
    deltas = sorted(np.subtract(v.dimensions, TEST_SET[0].dimensions).round(3).tolist()
                    for v in variants)
    assert len(variants) == 4 and all(sorted(np.abs(d))[-1] == 0.1 for d in deltas)


def test_mirror_symmetry_maps_shoulder_to_shoulder(shirt):
    maps = symmetry_maps(shirt.mesh)
    assert len(maps) == 2            # identity and the turn (mirror + swapped layers)
    left, right = shirt.configurations["shoulders"]
    assert maps[1][left] == right and maps[1][right] == left
    # Turning the shirt around is the same grasp; swapping only one side is not.
    assert grasp_within((right, left), (left, right), _record(shirt), maps)
    assert not grasp_within((right, right + 1), (left, right), _record(shirt), maps[:1])


def test_a_towel_has_four_symmetries(towel):
    assert len(symmetry_maps(towel.mesh)) == 4


def test_transfer_vertex_finds_the_same_place_on_a_size_variant(shirt):
    bigger = build_article(ArticleSpec("big", ClothingType.T_SHIRT, (0.50, 0.65, 0.18),
                                       max_area=60e-4))
    source, target = _record(shirt), _record(bigger)
    for name in ("shoulder_left", "hem_right"):
        moved = transfer_vertex(source, target, shirt.landmarks[name])
        assert bigger.geodesics[moved, bigger.landmarks[name]] < 0.06


def test_grippers_farther_apart_than_the_cloth_reaches_are_refused_at_once(towel):
    record = precompute(towel, fast_solver(towel), HmmParameters())
    a, b = towel.configurations["top_corners"]
    with pytest.raises(SimulationDidNotConverge, match="reaches at most"):
        two_point_configuration(record, a, b, 1.01 * SIGMA * towel.geodesics[a, b],
                                fast_solver(record))



def _record(article):
    """Records without simulations: enough for geodesic scoring."""
    from brass_cloth.library import ArticleRecord, PairSimulations

    empty = PairSimulations(np.zeros((0, 2), dtype=int), np.zeros(0),
                            np.zeros((0, article.mesh.n_vertices, 3)))
    return ArticleRecord(article.spec, article.mesh, article.landmarks, article.configurations,
                         article.default_configuration, article.geodesics,
                         np.zeros((article.mesh.n_vertices,) * 2), empty)
