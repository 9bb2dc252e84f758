"""Multimodal blending: the ranking SVM learns to put the true object first from examples,
and its threshold separates declared objects from imposters."""

from __future__ import annotations

import numpy as np
import pytest
from brass_recognition import DetectionConfig
from brass_recognition.blending import (
    ClusterEvidence,
    Example,
    blend_features,
    blended_scores,
    choose_threshold,
    declarable,
    train_weights,
)

# these scores' colour is only informative on saturated images, so the colour ratio check
# that detection applies before blending does not hold for them: at a ratio of 0 it passes
# every candidate with any colour agreeing, which all of these have
NO_COLOUR_CHECK = DetectionConfig(ratio_color=0.0)


def evidence(rng: np.random.Generator, truth: int | None, n: int = 4) -> ClusterEvidence:
    """Noisy scores in which, when present, the true object explains more features; its
    colour score is only informative on saturated images."""
    saturation = rng.uniform(0, 1)
    raw = rng.uniform(0, 20, (n, 4))
    if truth is not None:
        raw[truth, 0] += 25
        raw[truth, 1] += 15
        raw[truth, 2] += 30 * saturation
    return ClusterEvidence(np.arange(n), raw, np.array([60.0, 60.0, 60.0]), saturation,
                           rng.uniform(0, 1), rng.uniform(0.1, 0.6, n))


def examples(seed: int, count: int, make=evidence) -> list[Example]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        truth = None if rng.random() < 0.3 else int(rng.integers(4))
        out.append(Example(make(rng, truth), truth))
    return out


def accuracy(blending, test: list[Example], metafeatures: bool) -> float:
    key = "metafeatures" if metafeatures else "plain"
    right = 0
    for ex in test:
        scores = blended_scores(blending, ex.evidence, metafeatures)
        top = int(np.argmax(scores))
        declared = scores[top] > blending.thresholds[key]
        right += (ex.truth is None and not declared) or (declared and top == ex.truth)
    return right / len(test)


def test_products_of_metafeatures_and_scores():
    e = evidence(np.random.default_rng(0), 1)
    assert blend_features(e, metafeatures=False).shape == (4, 5)
    assert blend_features(e, metafeatures=True).shape == (4, 8 * 5)


@pytest.mark.slow
def test_the_ranking_svm_learns_to_declare_the_true_object():
    blending = train_weights(examples(1, 600), config=NO_COLOUR_CHECK)
    test = examples(2, 300)
    assert accuracy(blending, test, metafeatures=True) > 0.9
    assert accuracy(blending, test, metafeatures=False) > 0.85


def test_shuffled_training_labels_lose_the_ranking():
    shuffled = train_weights(examples(1, 600), shuffle_labels=True, config=NO_COLOUR_CHECK)
    learned = train_weights(examples(1, 600), config=NO_COLOUR_CHECK)
    test = examples(2, 300)
    assert accuracy(shuffled, test, True) < accuracy(learned, test, True) - 0.2


def untextured(rng: np.random.Generator, truth: int | None) -> ClusterEvidence:
    """A cluster whose few image gradients (an untextured surface) give every candidate
    spurious descriptor matches: a score that declares a textured object is an imposter's
    there. Only the gradient-fraction metafeature tells the two kinds of cluster apart, and
    it is the same for every candidate of a cluster."""
    gradients = rng.uniform(0, 1)
    raw = rng.uniform(0, 20, (4, 4))
    if truth is not None:
        raw[truth, :3] += [25, 15, 15]
    if gradients < 0.4:
        raw[:, :2] += 30
    return ClusterEvidence(np.arange(4), raw, np.array([60.0, 60.0, 60.0]),
                           rng.uniform(0, 1), gradients, rng.uniform(0.1, 0.6, 4))


@pytest.mark.parametrize("seed", [1, 5])
def test_metafeatures_learn_what_a_score_is_worth_on_a_cluster(seed):
    # ranking the candidates of a cluster alone does not learn this (0.87-0.89 right with
    # metafeatures here, 0.94-0.97 with "nothing" ranked above an imposter's candidates)
    blending = train_weights(examples(seed, 600, untextured), config=NO_COLOUR_CHECK)
    test = examples(seed + 1, 300, untextured)
    assert accuracy(blending, test, metafeatures=True) > 0.92
    assert accuracy(blending, test, True) > accuracy(blending, test, False) + 0.03


def test_examples_without_any_candidate_are_refused():
    empty = ClusterEvidence(np.zeros(0, np.int64), np.zeros((0, 4)), np.array([5.0, 5, 5]),
                            0.5, 0.5, np.zeros(0))
    with pytest.raises(ValueError, match="no training example has a candidate object"):
        train_weights([Example(empty, None), Example(empty, 3)])


def test_a_candidate_is_declarable_on_its_colour_and_its_inliers_or_enough_colour():
    raw = np.array([[20.0, 10, 30, 5],      # colour agrees, RANSAC inliers
                    [20.0, 10, 3, 5],       # colour contradicts the pose
                    [0.0, 0, 30, 5]])       # colour agrees, no RANSAC pose
    config = DetectionConfig()
    many = ClusterEvidence(np.arange(3), raw, np.array([60.0, 40.0, 20.0]), 0.5, 0.5,
                           np.ones(3))
    assert declarable(many, config).tolist() == [True, False, True]
    few = ClusterEvidence(np.arange(3), np.minimum(raw, [20, 10, 8, 5]),
                          np.array([60.0, 8.0, 20.0]), 0.5, 0.5, np.ones(3))
    assert declarable(few, config).tolist() == [True, False, False]   # < 10 colour queries
    none = ClusterEvidence(np.arange(3), raw * [1, 1, 0, 1], np.array([60.0, 0.0, 20.0]),
                           0.5, 0.5, np.ones(3))
    assert declarable(none, config).tolist() == [True, True, False]   # no colour to check


def test_a_colour_contradicted_imposter_does_not_set_the_threshold():
    weights = np.array([1.0, 0.0, 0.0, 0.0, 0.0])          # s^NN / |F_sift| alone
    counts = np.array([100.0, 40.0, 50.0])

    def example(nn: float, colour: float, truth: int | None) -> Example:
        e = ClusterEvidence(np.array([0]), np.array([[nn, 0.0, colour, 0.0]]), counts, 0.5,
                            0.5, np.ones(1))
        return Example(e, truth)

    # imposters scoring between two groups of true objects, their colours disagreeing
    found = ([example(50 + i, 35, 0) for i in range(10)]
             + [example(40 + i % 10, 2, None) for i in range(25)]
             + [example(30 + i, 35, 0) for i in range(10)])
    with_check = choose_threshold(found, weights, metafeatures=False)
    without = choose_threshold(found, weights, False, DetectionConfig(ratio_color=0.0))
    assert with_check < 0.30                 # every true object declared
    assert 0.49 < without < 0.50             # above the imposters, losing the low ones
