"""Leave-one-scene-out threshold selection (Section 2.3.2 of the source): the threshold a
scene is scored with is the one with the highest F-score pooled over every *other* scene,
so no scene is scored with a threshold tuned on its own detections. A calibration
(``calibrate``) pools every scene instead: its thresholds are for other scenes.

The input is a sweep: for each scene, the detection counts it gets at each candidate
threshold. Counts are pooled (sums of true/false positives and misses, as Tables 2.3-2.5
count (scene, label) pairs), never averaged per scene.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DetectionCounts:
    """One scene's counts at one threshold."""

    true_positives: int
    false_positives: int
    false_negatives: int


def pooled_f_score(counts: Sequence[DetectionCounts]) -> float:
    """F-score of the summed counts; precision (recall) of nothing declared (to find) is 1."""
    return precision_recall_f(total(counts))[2]


def total(counts: Iterable[DetectionCounts]) -> DetectionCounts:
    """The counts summed (pooled) over scenes."""
    rows = list(counts)
    return DetectionCounts(sum(c.true_positives for c in rows),
                           sum(c.false_positives for c in rows),
                           sum(c.false_negatives for c in rows))


def precision_recall_f(counts: DetectionCounts) -> tuple[float, float, float]:
    """Precision, recall and F-score of pooled counts; precision (recall) of nothing
    declared (to find) is 1."""
    tp, fp, fn = counts.true_positives, counts.false_positives, counts.false_negatives
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return precision, recall, f


def leave_one_scene_out(sweep: Sequence[Sequence[DetectionCounts]],
                        shape: tuple[int, ...] | None = None) -> list[int]:
    """For each scene ``i``, the index of the threshold that maximises the pooled F-score of
    ``sweep[j][t]`` over the scenes ``j != i``. Ties go to the middle of the tied settings,
    the choice least sensitive to the scenes left out: of thresholds in order, the middle
    of the tied indices; of a grid of several thresholds flattened (``shape``, the last
    varying fastest: the bench's blending threshold x colour ratio x consistency share),
    the tied setting nearest the centre of the tied ones, in grid steps along every axis,
    where the middle of the flattened indices may fall at an edge of the later axes."""
    if len(sweep) < 2:
        raise ValueError(f"leave-one-scene-out needs at least 2 scenes, got {len(sweep)}")
    counts = _counts(sweep, shape)
    total = counts.sum(axis=0)
    return [_best(total - own, shape) for own in counts]


def pooled_choice(sweep: Sequence[Sequence[DetectionCounts]],
                  shape: tuple[int, ...] | None = None) -> int:
    """The index of the threshold that maximises the F-score pooled over every scene of
    ``sweep`` (a calibration's choice: no scene is held out), ties broken as in
    ``leave_one_scene_out``."""
    if not sweep:
        raise ValueError("choosing a threshold needs at least 1 scene, got none")
    return _best(_counts(sweep, shape).sum(axis=0), shape)


def _counts(sweep: Sequence[Sequence[DetectionCounts]],
            shape: tuple[int, ...] | None) -> np.ndarray:
    """(scenes, thresholds, 3): true positives, false positives and misses."""
    widths = {len(row) for row in sweep}
    if len(widths) != 1 or 0 in widths:
        raise ValueError("every scene must be swept over the same, non-empty list of "
                         f"thresholds; got {sorted(widths)} thresholds per scene")
    if shape is not None and int(np.prod(shape)) != len(sweep[0]):
        raise ValueError(f"a grid of shape {shape} has {int(np.prod(shape))} settings, but "
                         f"the scenes were swept over {len(sweep[0])}")
    return np.array([[(c.true_positives, c.false_positives, c.false_negatives) for c in row]
                     for row in sweep], np.int64)


def _best(pooled: np.ndarray, shape: tuple[int, ...] | None) -> int:
    tp, fp, fn = pooled.T
    precision = np.where(tp + fp > 0, tp / np.maximum(tp + fp, 1), 1.0)
    recall = np.where(tp + fn > 0, tp / np.maximum(tp + fn, 1), 1.0)
    f = np.where(precision + recall > 0,
                 2 * precision * recall / np.maximum(precision + recall, 1e-12), 0.0)
    return _middle(np.flatnonzero(np.isclose(f, f.max(), rtol=0.0, atol=1e-12)), shape)


def _middle(tied: np.ndarray, shape: tuple[int, ...] | None) -> int:
    if shape is None or len(shape) < 2:
        return int(tied[len(tied) // 2])
    steps = np.array(np.unravel_index(tied, shape), float).T      # (tied, axes)
    off_centre = np.linalg.norm(steps - steps.mean(axis=0), axis=1)
    return int(tied[int(np.argmin(off_centre))])      # the first of equally central ones
