"""Resting poses: hypotheses that stand an object on the scene's table the way it stood on
the turntable in training.

Algorithm 1 needs three SIFT correspondences that agree, so an object with little texture
(a one-colour cup, a lemon) gets no pose at all, and a textured one whose correspondences
are mostly wrong gets a poor one. Objects on a table mostly rest on the face they were
trained on, and then only three numbers are free: the turn about the table's normal and the
position on it. So for each candidate object this searches those: a dozen starting turns,
each refined by ICP restricted to the table plane (the cluster's points matched to the
model's, a 2-D rigid fit of the matches), and keeps the poses that explain the most of the
cluster. The turns are refined side by side (one k-d query a round for all of them), the
first two rounds on every other point, then only the four with the most matches: a third
of the queries of refining all twelve to the end, and the same best pose on 60 test
clusters. The model side is the colour model's points thinned to one per 2 mm cell
(``MODEL_CELL_M``): a colour model holds 5,000-190,000 points, several per 2 mm, and a
nearest-neighbour query costs with the density of the tree, so the search is 2.4 times
faster on it (6.2 against 2.6 ms on 518 searches of eight 35-object scenes), while each
model point is stood in for by its cell's centroid, less than the cell's diagonal (3.5 mm)
away, against the 1 cm inlier distance. Verification then scores the poses with the full
models, like any RANSAC pose; the better one per object is kept. Objects lying some other
way still have their RANSAC pose.

The support plane comes from training (the turntable, ``metadata["support_plane"]`` of a
model) and the table from segmentation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import Plane, transform, voxel_groups
from .model import ObjectModel

YAW_STEPS = 12
ICP_ITERATIONS = 6
MATCH_DISTANCE_M = 0.02   # a cluster point further than this from the model is not matched
INLIER_DISTANCE_M = 0.01
MAX_POINTS = 200          # cluster points used (evenly subsampled)
KEEP = 2                  # the best poses per object, by inliers
COARSE_ROUNDS = 2         # the first rounds run every turn on every COARSE_STRIDE-th point;
COARSE_STRIDE = 2         # then only the TURNS_KEPT turns with the most matches go on
TURNS_KEPT = 4
MODEL_CELL_M = 0.002      # the model's points, one (their centroid) per cell this size


def _frame(normal: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """A 4×4 ``frame_from_parent`` whose z axis is ``normal`` and origin ``origin``."""
    z = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(z, x), z])
    pose = np.eye(4)
    pose[:3, :3] = rotation
    pose[:3, 3] = -rotation @ origin
    return pose


@dataclass(frozen=True)
class RestingModel:
    """An object's model points in its resting frame: z up from the support plane, the
    vertical axis through the points' centroid."""

    rest_from_object: np.ndarray
    points: np.ndarray          # (k, 3) in the resting frame
    tree: cKDTree
    radius: float               # median horizontal distance from the axis

    @classmethod
    def of(cls, model: ObjectModel) -> RestingModel | None:
        plane = model.metadata.get("support_plane")
        if plane is None or len(model.feature("color")) < 10:
            return None
        normal, offset = np.asarray(plane[:3], float), float(plane[3])
        local = model.feature("color").points.astype(np.float64)
        centre = local.mean(axis=0)
        foot = centre - (normal @ centre + offset) * normal  # on the support, below centre
        rest_from_object = _frame(normal, foot)
        points = transform(rest_from_object, local)
        points = voxel_groups(points, MODEL_CELL_M).mean(points).astype(np.float64)
        return cls(rest_from_object, points, cKDTree(points),
                   float(np.median(np.linalg.norm(points[:, :2], axis=1))))


def _turns(angles: np.ndarray) -> np.ndarray:
    """(m, 2, 2) rotations by ``angles`` (m,)."""
    c, s = np.cos(angles), np.sin(angles)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def _fit_2d(source: np.ndarray, target: np.ndarray, weight: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """Per row of the batch, the turn (m,) and shift (m, 2) that best move ``source``
    (m, n, 2) onto ``target`` (n, 2), counting point i of row j with ``weight[j, i]`` (0/1)."""
    total = np.maximum(weight.sum(axis=1, keepdims=True), 1.0)
    a = (weight[..., None] * source).sum(axis=1) / total
    b = (weight[..., None] * target[None]).sum(axis=1) / total
    h = np.einsum("mn,mni,mnj->mij", weight, source - a[:, None], target[None] - b[:, None])
    angles = np.arctan2(h[:, 0, 1] - h[:, 1, 0], h[:, 0, 0] + h[:, 1, 1])
    return angles, b - np.einsum("mij,mj->mi", _turns(angles), a)


@dataclass(frozen=True)
class ClusterOnTable:
    """A cluster's points in a frame on the table (z up from it), once per cluster: every
    candidate object's search starts from them."""

    points: np.ndarray          # (n, 3), subsampled to MAX_POINTS
    camera_from_table: np.ndarray
    centre: np.ndarray          # (2,) the points' horizontal centroid
    away: np.ndarray            # (2,) unit, horizontally from the camera to the centre

    @classmethod
    def of(cls, table: Plane, points: np.ndarray) -> ClusterOnTable | None:
        if len(points) < 10:
            return None
        points = points[:: max(1, len(points) // MAX_POINTS)]
        middle = points.mean(axis=0)
        table_from_camera = _frame(table.normal,
                                   middle - table.distance(middle[None])[0] * table.normal)
        cluster = transform(table_from_camera, points)
        centre = cluster[:, :2].mean(axis=0)
        away = centre - transform(table_from_camera, np.zeros((1, 3)))[0, :2]
        away /= max(float(np.linalg.norm(away)), 1e-9)
        return cls(cluster, np.linalg.inv(table_from_camera), centre, away)


def resting_poses(resting: RestingModel, table: Plane, points: np.ndarray) -> list[
        tuple[np.ndarray, int]]:
    """Up to ``KEEP`` poses (4×4 ``camera_from_object``) that rest the object on ``table``
    (camera frame, normal up) and explain the cluster's camera-frame ``points``, each with
    the count of points within ``INLIER_DISTANCE_M`` of the model."""
    cluster = ClusterOnTable.of(table, points)
    return [] if cluster is None else poses_on(resting, cluster)


def poses_on(resting: RestingModel, on_table: ClusterOnTable) -> list[tuple[np.ndarray, int]]:
    """``resting_poses`` for a cluster already put in the table's frame. The turns are
    refined side by side: one k-d query a round for all of them; coarsely at first (every
    ``COARSE_STRIDE``-th point), then only the most promising ``TURNS_KEPT``."""
    every = on_table.points
    angles = 2 * np.pi * np.arange(YAW_STEPS) / YAW_STEPS
    shifts = np.tile(on_table.centre + 0.5 * resting.radius * on_table.away,  # behind the
                     (YAW_STEPS, 1))                                          # surface
    inliers = np.full(YAW_STEPS, -1)  # counted at full resolution; -1: dropped
    active = np.arange(YAW_STEPS)  # the turns still being refined
    for iteration in range(ICP_ITERATIONS + 1):
        coarse = iteration < COARSE_ROUNDS
        cluster = every[::COARSE_STRIDE] if coarse else every
        # the cluster in each active turn's resting frame: p_local = (p - shift) @ R
        local_xy = np.einsum("mni,mij->mnj", cluster[None, :, :2] - shifts[active, None],
                             _turns(angles[active]))
        local = np.concatenate([local_xy, np.broadcast_to(
            cluster[None, :, 2:], (len(active), len(cluster), 1))], axis=2)
        dist, index = resting.tree.query(local.reshape(-1, 3), k=1,
                                         distance_upper_bound=MATCH_DISTANCE_M)
        dist, index = dist.reshape(local.shape[:2]), index.reshape(local.shape[:2])
        matched = np.isfinite(dist)
        matches = matched.sum(axis=1)
        if not coarse:  # the last query counts the inliers of the pose it ended on, also
            inliers[active] = (dist < INLIER_DISTANCE_M).sum(axis=1)  # for turns that stop
        if iteration == ICP_ITERATIONS:
            break
        rows = np.flatnonzero(matches >= 5)  # the others stop: too few matches to refine
        if iteration == COARSE_ROUNDS - 1:  # the coarse rounds are over: the best go on
            rows = rows[np.argsort(-matches[rows], kind="stable")[:TURNS_KEPT]]
        if len(rows) == 0:
            break
        source = resting.points[np.where(matched[rows], index[rows], 0), :2]
        angles[active[rows]], shifts[active[rows]] = _fit_2d(
            source, cluster[:, :2], matched[rows].astype(np.float64))
        active = active[rows]
    poses = []
    for step in np.argsort(-inliers, kind="stable")[:KEEP]:
        if inliers[step] < 0:
            break
        placed = np.eye(4)
        placed[:2, :2] = _turns(angles[step:step + 1])[0]
        placed[:2, 3] = shifts[step]
        poses.append((on_table.camera_from_table @ placed @ resting.rest_from_object,
                      int(inliers[step])))
    return poses
