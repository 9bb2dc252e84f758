"""Leave-one-scene-out threshold selection (Section 2.3.2 of the source): the threshold a
scene is scored with is the one with the highest F-score pooled over every *other* scene,
so no scene is scored with a threshold tuned on its own detections.

The input is a sweep: for each scene, the detection counts it gets at each candidate
threshold. Counts are pooled (sums of true/false positives and misses, as Tables 2.3-2.5
count (scene, label) pairs), never averaged per scene.
"""

from __future__ import annotations

from collections.abc import Sequence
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
    tp = sum(c.true_positives for c in counts)
    fp = sum(c.false_positives for c in counts)
    fn = sum(c.false_negatives for c in counts)
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    return 2 * precision * recall / (precision + recall) if precision + recall else 0.0


def leave_one_scene_out(sweep: Sequence[Sequence[DetectionCounts]]) -> list[int]:
    """For each scene ``i``, the index of the threshold that maximises the pooled F-score of
    ``sweep[j][t]`` over the scenes ``j != i``. Ties go to the middle of the tied indices
    (the thresholds are expected in order, and the middle of a plateau is the choice least
    sensitive to the scenes left out). A grid of two thresholds flattened (the bench's
    blending threshold x colour ratio, the last varying fastest) is ordered by the first,
    so its ties go to the middle in the first and may fall at an edge of the second."""
    if len(sweep) < 2:
        raise ValueError(f"leave-one-scene-out needs at least 2 scenes, got {len(sweep)}")
    widths = {len(row) for row in sweep}
    if len(widths) != 1 or 0 in widths:
        raise ValueError("every scene must be swept over the same, non-empty list of "
                         f"thresholds; got {sorted(widths)} thresholds per scene")
    counts = np.array([[(c.true_positives, c.false_positives, c.false_negatives) for c in row]
                       for row in sweep], np.int64)            # (scenes, thresholds, 3)
    total = counts.sum(axis=0)
    chosen = []
    for own in counts:
        tp, fp, fn = (total - own).T
        precision = np.where(tp + fp > 0, tp / np.maximum(tp + fp, 1), 1.0)
        recall = np.where(tp + fn > 0, tp / np.maximum(tp + fn, 1), 1.0)
        f = np.where(precision + recall > 0,
                     2 * precision * recall / np.maximum(precision + recall, 1e-12), 0.0)
        best = np.flatnonzero(np.isclose(f, f.max(), rtol=0.0, atol=1e-12))
        chosen.append(int(best[len(best) // 2]))
    return chosen
