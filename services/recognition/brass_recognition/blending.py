"""Multimodal blending of Section 2.2.4.3: feature-weighted linear stacking turned into a
ranking SVM. For each candidate object of a cluster the feature vector holds every product
of a metafeature (Table 2.2) with a model score; a linear ranking SVM learns weights so the
true object outscores the others and, on an imposter, "nothing" outscores every candidate
(``fit_ranking_svm``), and a threshold on the best declarable score (the colour ratio check
holds first) rejects imposters. The SVM ranks every candidate; only the
declaration applies the check.

Training data are simulated occlusions of training views (Section 2.2.4.3): a view's
object cut by a random half-plane, recoloured by a random lighting gain, queried on a
shifted grid, and scored against models built from the *other* views; dropping the true
object from the candidates makes the imposter examples the SVM learns to reject and the
threshold is chosen on.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .config import DetectionConfig
from .model import Blending

SCORES = ("ransac", "sift", "color", "shape", "ransac_relative")
META = ("constant", "saturation", "gradient_fraction", "visible_ratio", "first_ransac",
        "first_color", "first_shape", "first_sift")
WITH_META = "metafeatures"
WITHOUT_META = "plain"
# the SVM's C. Weights learned on simulated occlusions must carry over to scenes, whose
# scores run lower (partial and undersegmented clusters, fewer queries): at C = 1 the 40
# weights with metafeatures fit the simulations best and the scenes worst. Chosen on fresh
# validation scenes, never the bench's (README: all components, F on 4 splits)
REGULARISATION = 0.01


@dataclass(frozen=True)
class ClusterEvidence:
    """Raw scores of the candidate objects of one cluster and what metafeatures need."""

    objects: np.ndarray        # (n,) library indices
    raw: np.ndarray            # (n, 4): s^NN, s^SIFT, s^color, s^shape
    query_counts: np.ndarray   # (3,): |F_sift|, |F_color|, |F_shape|
    saturation: float
    gradient_fraction: float
    visible_ratio: np.ndarray  # (n,)

    def only(self, keep: np.ndarray) -> ClusterEvidence:
        """The evidence of the candidates ``keep`` selects (a boolean mask): the cluster's
        own numbers stay, and "ranked first" is then among these alone."""
        return replace(self, objects=self.objects[keep], raw=self.raw[keep],
                       visible_ratio=self.visible_ratio[keep])


def score_matrix(e: ClusterEvidence) -> np.ndarray:
    counts = np.maximum(e.query_counts, 1.0)
    top = max(float(e.raw[:, 0].max()), 1.0) if len(e.raw) else 1.0
    return np.column_stack([e.raw[:, 0] / counts[0], e.raw[:, 1] / counts[0],
                            e.raw[:, 2] / counts[1], e.raw[:, 3] / counts[2],
                            e.raw[:, 0] / top])


def meta_matrix(e: ClusterEvidence) -> np.ndarray:
    n = len(e.raw)
    first = [(e.raw[:, j] >= e.raw[:, j].max()) & (e.raw[:, j] > 0) for j in (0, 2, 3, 1)]
    return np.column_stack([np.ones(n), np.full(n, e.saturation),
                            np.full(n, e.gradient_fraction), np.minimum(e.visible_ratio, 2.0),
                            *[f.astype(float) for f in first]])


def blend_features(e: ClusterEvidence, metafeatures: bool) -> np.ndarray:
    scores = score_matrix(e)
    meta = meta_matrix(e) if metafeatures else np.ones((len(e.raw), 1))
    return (meta[:, :, None] * scores[:, None, :]).reshape(len(e.raw), -1)


def colour_passes(e: ClusterEvidence, ratio_color: float) -> np.ndarray:
    """Which candidates pass the colour ratio check s^color / |F^color| > r_color (all of
    them when the cluster has no colour queries)."""
    if e.query_counts[1] <= 0:
        return np.ones(len(e.objects), bool)
    return np.asarray(e.raw[:, 2] / e.query_counts[1] > ratio_color)


def declarable(e: ClusterEvidence, config: DetectionConfig) -> np.ndarray:
    """Which candidates blending may declare: the colour ratio check holds with blending
    too (the source's second threshold beside the blending one, Section 2.3.2), and the
    pose has ``min_inliers`` RANSAC inliers or the cluster enough colour queries to judge
    it without them (an untextured object on a resting pose)."""
    return colour_passes(e, config.ratio_color) & (
        (e.raw[:, 0] >= config.min_inliers) | (e.query_counts[1] >= 10))


def blended_scores(blending: Blending, e: ClusterEvidence, metafeatures: bool) -> np.ndarray:
    key = WITH_META if metafeatures else WITHOUT_META
    return blend_features(e, metafeatures) @ np.asarray(blending.weights[key])


@dataclass(frozen=True)
class Example:
    evidence: ClusterEvidence
    truth: int | None          # library index of the true object, None for an imposter


def fit_ranking_svm(examples: list[Example], metafeatures: bool, shuffle_labels: bool = False,
                    seed: int = 0, config: DetectionConfig | None = None
                    ) -> tuple[np.ndarray, float]:
    """Weights of a linear ranking SVM with a reject option, and the threshold that
    maximises F-score on the examples.

    An example's options are its candidate objects and "nothing", which scores a learned
    bias (an extra feature of -1 on every candidate, 0 on nothing). The SVM learns that the
    right option outscores every other on pairwise differences: the true object every other
    candidate and nothing; nothing every candidate of an imposter, or of a cluster whose
    object is not among its candidates. Within one cluster a metafeature is the same for
    every candidate (saturation, gradient fraction), so ranking the candidates alone only
    lets it rescale their score differences; ranked against nothing it also sets what a
    score is worth on this kind of cluster, which is what rejecting imposters needs. The
    bias only anchors the training; the threshold stored is the F-score's best."""
    from sklearn.svm import LinearSVC

    rng = np.random.default_rng(seed)
    diffs = []
    for ex in examples:
        objects = ex.evidence.objects
        if len(objects) == 0:
            continue
        phi = blend_features(ex.evidence, metafeatures)
        options = np.vstack([np.column_stack([phi, -np.ones(len(phi))]),
                             np.zeros(phi.shape[1] + 1)])           # the last: nothing
        right = len(phi)
        if ex.truth is not None and ex.truth in objects:
            right = int(np.flatnonzero(objects == ex.truth)[0])
        if shuffle_labels:
            right = int(rng.integers(len(options)))
        diffs.append(options[right] - np.delete(options, right, axis=0))
    if not diffs:
        raise ValueError("blending: no training example has a candidate object")
    x = np.concatenate(diffs)
    signs = np.where(rng.random(len(x)) < 0.5, -1.0, 1.0)
    svm = LinearSVC(C=REGULARISATION, fit_intercept=False, max_iter=20000)
    svm.fit(x * signs[:, None], signs)
    weights = svm.coef_.ravel()[:-1]
    return weights, choose_threshold(examples, weights, metafeatures, config)


def choose_threshold(examples: list[Example], weights: np.ndarray, metafeatures: bool,
                     config: DetectionConfig | None = None) -> float:
    """The threshold on the best declarable blended score (as ``Recognizer.decide`` sees it
    under ``config``) with the highest F-score on ``examples``."""
    config = config or DetectionConfig()
    best, correct, positives = [], [], 0
    for ex in examples:
        positives += ex.truth is not None
        eligible = declarable(ex.evidence, config)
        if not eligible.any():
            continue
        scores = np.where(eligible, blend_features(ex.evidence, metafeatures) @ weights,
                          -np.inf)
        top = int(np.argmax(scores))
        best.append(float(scores[top]))
        correct.append(ex.truth is not None and int(ex.evidence.objects[top]) == ex.truth)
    if not best:
        return 0.0
    order = np.argsort(best)[::-1]
    hits = np.cumsum(np.asarray(correct)[order])
    declared = np.arange(1, len(order) + 1)
    f = 2 * hits / (declared + max(positives, 1))
    k = int(np.argmax(f))
    below = best[order[k + 1]] if k + 1 < len(order) else best[order[k]] - 1.0
    return float((best[order[k]] + below) / 2)


def train_weights(examples: list[Example], shuffle_labels: bool = False,
                  config: DetectionConfig | None = None) -> Blending:
    """Both sets of weights, each with the threshold that suits detection under ``config``
    (the default detection's when None)."""
    weights, thresholds = {}, {}
    for key, meta in ((WITH_META, True), (WITHOUT_META, False)):
        w, t = fit_ranking_svm(examples, meta, shuffle_labels, config=config)
        weights[key], thresholds[key] = w.tolist(), t
    return Blending(weights, thresholds, len(examples))


def train_blending(library: Any, objects: Mapping[str, Sequence[Any]], examples: int,
                   progress: Callable[[float, str], None] | None = None, seed: int = 0,
                   training: Any = None, shuffle_labels: bool = False) -> Blending:
    """Blending weights from ``examples`` simulated occlusions of the training views."""
    from .occlusions import simulated_examples
    found = simulated_examples(library, objects, examples, seed, progress, training)
    return train_weights(found, shuffle_labels)
