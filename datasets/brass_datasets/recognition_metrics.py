"""Metrics of the instance recognition benchmark (Section 2.4 of the source).

Detection is scored over (scene, label) pairs, as the source's Tables 2.3-2.5 are: a reported
label that names an object in the scene is a true positive (each object matched once), any
other report a false positive, an object not reported a false negative. Objects hidden
behind others down to less than ``MIN_VISIBLE`` of their pixels are *optional*: reporting
one is neither a hit nor a false alarm, missing one costs nothing. Imposters are never in
the truth's labels, so reporting a library label for one is a false positive.

Pose is scored by ADD-S (Hinterstoisser et al. 2012): the mean distance from each model
point under the true pose to the nearest model point under the reported pose, which is fair
to symmetric objects. A pose is correct when ADD-S is below ``POSE_THRESHOLD`` × the
object's diameter; ADD-S recall is correct poses / objects that count.

A failed scene (an error instead of an answer) counts every object as missed: failures are
never dropped from the denominators.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

MIN_VISIBLE = 0.1
POSE_THRESHOLD = 0.1


@dataclass
class SceneScore:
    true_positives: int = 0
    false_positives: int = 0
    false_negatives: int = 0
    pose_correct: int = 0
    add_s: list[float] = field(default_factory=list)               # per true positive, m
    add_s_ratio: list[float] = field(default_factory=list)         # ADD-S / diameter
    translation_error: list[float] = field(default_factory=list)   # model centre, m
    rotation_error_deg: list[float] = field(default_factory=list)
    failed: bool = False
    # which: the objects that counted and were not reported, with their visible fraction,
    # and the labels reported that match nothing in the scene
    missed: list[tuple[str, float]] = field(default_factory=list)
    false_labels: list[str] = field(default_factory=list)

    @property
    def counted(self) -> int:
        """Objects that count for recall."""
        return self.true_positives + self.false_negatives

    def as_metrics(self) -> dict[str, float]:
        """Per-case counts, whose sums give the split's metrics (``summarize_counts``)."""
        return {"true_positives": float(self.true_positives),
                "false_positives": float(self.false_positives),
                "false_negatives": float(self.false_negatives),
                "pose_correct": float(self.pose_correct)}


def as_matrix(pose: Any) -> np.ndarray:
    """A 4×4 from a 4×4 array or nested list, or anything with ``matrix()`` (brass.Pose)."""
    matrix = pose.matrix() if hasattr(pose, "matrix") else pose
    out = np.asarray(matrix, np.float64)
    if out.shape != (4, 4):
        raise ValueError(f"a pose must be 4×4 or a brass.Pose, got shape {out.shape}")
    return out


def add_s(reported: np.ndarray, true: np.ndarray, points: np.ndarray) -> float:
    at_true = points @ true[:3, :3].T + true[:3, 3]
    at_reported = points @ reported[:3, :3].T + reported[:3, 3]
    gaps = np.linalg.norm(at_true[:, None, :] - at_reported[None, :, :], axis=-1)
    return float(gaps.min(axis=1).mean())


def rotation_error_deg(reported: np.ndarray, true: np.ndarray) -> float:
    cos = (np.trace(reported[:3, :3].T @ true[:3, :3]) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def _countable(truth: dict[str, Any], min_visible: float) -> tuple[list[dict[str, Any]],
                                                                    list[dict[str, Any]]]:
    library = [o for o in truth["objects"] if not o["imposter"]]
    return ([o for o in library if o["visible_fraction"] >= min_visible],
            [o for o in library if o["visible_fraction"] < min_visible])


def score_scene(labels: Sequence[str], poses: Sequence[Any], truth: dict[str, Any],
                min_visible: float = MIN_VISIBLE) -> SceneScore:
    """One scene's detections (``labels[i]`` at ``poses[i]``, object in camera) against
    its ``truth.json``."""
    if len(labels) != len(poses):
        raise ValueError(f"{len(labels)} labels but {len(poses)} poses")
    counted, optional = _countable(truth, min_visible)
    unmatched = list(range(len(counted)))
    optional_left = list(range(len(optional)))
    score = SceneScore()
    for label, pose in zip(labels, poses, strict=True):
        reported = as_matrix(pose)
        candidates = [i for i in unmatched if counted[i]["label"] == label]
        if candidates:
            errors = {i: _pose_errors(reported, counted[i], truth) for i in candidates}
            best = min(candidates, key=lambda i: errors[i][0])
            unmatched.remove(best)
            _record(score, errors[best], counted[best]["diameter"])
            continue
        spare = [i for i in optional_left if optional[i]["label"] == label]
        if spare:
            optional_left.remove(spare[0])
        else:
            score.false_positives += 1
            score.false_labels.append(label)
    score.false_negatives = len(unmatched)
    score.missed = _visible(counted[i] for i in unmatched)
    return score


def _visible(objects: Iterable[dict[str, Any]]) -> list[tuple[str, float]]:
    return [(o["label"], float(o["visible_fraction"])) for o in objects]


def _pose_errors(reported: np.ndarray, obj: dict[str, Any],
                 truth: dict[str, Any]) -> tuple[float, float, float]:
    true = np.asarray(obj["pose"], np.float64)
    points = np.asarray(truth["model_points"][obj["label"]], np.float64)
    centre = np.r_[points.mean(axis=0), 1.0]
    shift = float(np.linalg.norm((reported @ centre - true @ centre)[:3]))
    return add_s(reported, true, points), shift, rotation_error_deg(reported, true)


def _record(score: SceneScore, errors: tuple[float, float, float], diameter: float) -> None:
    distance, shift, angle = errors
    score.true_positives += 1
    score.add_s.append(distance)
    score.add_s_ratio.append(distance / diameter)
    score.translation_error.append(shift)
    score.rotation_error_deg.append(angle)
    if distance < POSE_THRESHOLD * diameter:
        score.pose_correct += 1


def failed_scene(truth: dict[str, Any], min_visible: float = MIN_VISIBLE) -> SceneScore:
    counted, _ = _countable(truth, min_visible)
    return SceneScore(false_negatives=len(counted), failed=True, missed=_visible(counted))


def score_outputs(outputs: dict[str, Any], truth: dict[str, Any]) -> SceneScore:
    """A ``detect_objects`` reply (``labels``, ``poses``) against its truth."""
    for name in ("labels", "poses"):
        if name not in outputs:
            raise ValueError(f"detect_objects returned no {name!r}; it returned "
                             f"{sorted(outputs)}")
    return score_scene(list(outputs["labels"]), list(outputs["poses"]), truth)


@dataclass(frozen=True)
class RecognitionSummary:
    scenes: int
    failed: int
    true_positives: int
    false_positives: int
    false_negatives: int
    precision: float
    recall: float
    f_score: float
    add_s_recall: float


def summarize_counts(counts: Iterable[dict[str, float]], failed: int = 0) -> RecognitionSummary:
    """Precision, recall, F-score and ADD-S recall from per-scene counts (``as_metrics``)."""
    rows = list(counts)
    total = {k: sum(r[k] for r in rows) for k in ("true_positives", "false_positives",
                                                  "false_negatives", "pose_correct")}
    tp, fp, fn = total["true_positives"], total["false_positives"], total["false_negatives"]
    precision = tp / (tp + fp) if tp + fp else 1.0
    recall = tp / (tp + fn) if tp + fn else 1.0
    f_score = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    pose_recall = total["pose_correct"] / (tp + fn) if tp + fn else 1.0
    return RecognitionSummary(len(rows), failed, int(tp), int(fp), int(fn), precision, recall,
                              f_score, pose_recall)


def summarize(scores: Sequence[SceneScore]) -> RecognitionSummary:
    return summarize_counts([s.as_metrics() for s in scores],
                            failed=sum(s.failed for s in scores))


#: The pooled statistics a benchmark runner can report, computed from per-case counts.
STATISTICS = ("precision", "recall", "f_score", "add_s_recall")


def case_counts(outputs: dict[str, Any] | None, truth: dict[str, Any]) -> dict[str, float]:
    """One case's counts (``SceneScore.as_metrics``); ``outputs`` None for a failed case."""
    score = failed_scene(truth) if outputs is None else score_outputs(outputs, truth)
    return score.as_metrics()


def pooled(statistic: str, counts: Iterable[dict[str, float]]) -> float:
    """A ``STATISTICS`` value over cases from their ``case_counts`` (sums, not means of
    per-scene ratios, as the source's tables count (scene, label) pairs)."""
    if statistic not in STATISTICS:
        raise ValueError(f"unknown recognition statistic {statistic!r}; known: {STATISTICS}")
    return float(getattr(summarize_counts(counts), statistic))
