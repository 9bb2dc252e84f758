"""RANSAC pose estimation of Algorithm 1: for one candidate object, the rigid transform
that explains the most query-to-model descriptor correspondences within epsilon_3D; and
ICP of a declared pose onto its cluster's points."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import invert, kabsch, transform


@dataclass(frozen=True)
class PoseHypothesis:
    camera_from_object: np.ndarray   # 4x4
    inliers: int                      # s^NN


NO_POSE = PoseHypothesis(np.eye(4), 0)


def _triples(query: np.ndarray, model: np.ndarray, iterations: int, epsilon: float,
             rng: np.random.Generator) -> np.ndarray:
    """Up to ``iterations`` index triples whose query and model side lengths agree (a rigid
    motion keeps distances) and that are not degenerate."""
    n = len(query)
    draws = rng.integers(0, n, size=(iterations * 6, 3))
    distinct = (draws[:, 0] != draws[:, 1]) & (draws[:, 1] != draws[:, 2]) & (
        draws[:, 0] != draws[:, 2])
    draws = draws[distinct]
    ok = np.ones(len(draws), bool)
    for i, j in ((0, 1), (1, 2), (0, 2)):
        dq = np.linalg.norm(query[draws[:, i]] - query[draws[:, j]], axis=1)
        dm = np.linalg.norm(model[draws[:, i]] - model[draws[:, j]], axis=1)
        ok &= (np.abs(dq - dm) < 2 * epsilon) & (dm > 2 * epsilon)
    return draws[ok][:iterations]


def _count(poses: np.ndarray, query: np.ndarray, model: np.ndarray,
           epsilon: float) -> np.ndarray:
    moved = np.einsum("bij,nj->bni", poses[:, :3, :3], model) + poses[:, None, :3, 3]
    return (np.linalg.norm(moved - query[None], axis=2) < epsilon).sum(axis=1)


def ransac_pose(query: np.ndarray, model: np.ndarray, iterations: int, epsilon: float,
                rng: np.random.Generator) -> PoseHypothesis:
    """Correspondences ``query`` (camera frame) <-> ``model`` (object frame), both (n, 3)."""
    if len(query) < 3:
        return NO_POSE
    triples = _triples(query, model, iterations, epsilon, rng)
    if len(triples) == 0:
        return NO_POSE
    best_score, best_pose = -1, np.eye(4)
    for start in range(0, len(triples), 256):
        chunk = triples[start:start + 256]
        poses = kabsch(model[chunk], query[chunk])
        counts = _count(poses, query, model, epsilon)
        top = int(np.argmax(counts))
        if counts[top] > best_score:
            best_score, best_pose = int(counts[top]), poses[top]
    return refine(best_pose, query, model, epsilon)


def refine(pose: np.ndarray, query: np.ndarray, model: np.ndarray,
           epsilon: float) -> PoseHypothesis:
    """Least-squares re-fit on the inliers, kept only while it explains more of them."""
    score = int((np.linalg.norm(transform(pose, model) - query, axis=1) < epsilon).sum())
    for _ in range(3):
        inliers = np.linalg.norm(transform(pose, model) - query, axis=1) < epsilon
        if inliers.sum() < 3:
            break
        fitted = kabsch(model[inliers][None], query[inliers][None])[0]
        new_score = int((np.linalg.norm(transform(fitted, model) - query, axis=1)
                         < epsilon).sum())
        if new_score < score:
            break
        pose, score = fitted, new_score
    return PoseHypothesis(_polish(pose, query, model, epsilon), score)


def _polish(pose: np.ndarray, query: np.ndarray, model: np.ndarray,
            epsilon: float) -> np.ndarray:
    """A last least-squares fit on the correspondences within half of epsilon: the
    inlier count is taken at epsilon, but the pose should rest on the best of them."""
    for tolerance in (epsilon / 2, epsilon / 4):
        close = np.linalg.norm(transform(pose, model) - query, axis=1) < tolerance
        if close.sum() < 6:
            break
        pose = kabsch(model[close][None], query[close][None])[0]
    return pose


def icp_to_cluster(pose: np.ndarray, observed: np.ndarray, surface: np.ndarray,
                   tree: cKDTree, iterations: int, start_m: float, end_m: float
                   ) -> np.ndarray:
    """Point-to-point ICP of a declared pose (camera from object) onto the cluster's
    ``observed`` points (camera frame): each observed point is paired with the nearest
    model ``surface`` point (object frame, indexed by ``tree``) within a distance that
    shrinks from ``start_m`` to ``end_m``. Pairing from the observed side leaves the model's
    hidden and occluded parts out of the fit, and points of a neighbouring object that
    share the cluster find no partner."""
    for i in range(iterations):
        reach = start_m + (end_m - start_m) * i / max(iterations - 1, 1)
        local = transform(invert(pose), observed)
        distance, index = tree.query(local, distance_upper_bound=reach)
        paired = np.isfinite(distance)
        if paired.sum() < 6:
            break
        step = kabsch(local[paired][None], surface[index[paired]][None])[0]
        pose = pose @ invert(step)
    return pose
