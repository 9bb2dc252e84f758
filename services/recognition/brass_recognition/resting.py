"""Resting poses: hypotheses that stand an object on the scene's table the way it stood on
the turntable in training.

Algorithm 1 needs three SIFT correspondences that agree, so an object with little texture
(a one-colour cup, a lemon) gets no pose at all, and a textured one whose correspondences
are mostly wrong gets a poor one. Objects on a table mostly rest on the face they were
trained on, and then only three numbers are free: the turn about the table's normal and the
position on it. So for each candidate object this searches those: a dozen starting turns,
each refined by ICP restricted to the table plane (the cluster's points matched to the
model's, a 2-D rigid fit of the matches), and keeps the poses that explain the most of the
cluster. Verification then scores them like any RANSAC pose; the better one per object is
kept. Objects lying some other way still have their RANSAC pose.

The support plane comes from training (the turntable, ``metadata["support_plane"]`` of a
model) and the table from segmentation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import Plane, transform
from .model import ObjectModel

YAW_STEPS = 12
ICP_ITERATIONS = 6
MATCH_DISTANCE_M = 0.02   # a cluster point further than this from the model is not matched
INLIER_DISTANCE_M = 0.01
MAX_POINTS = 200          # cluster points used (evenly subsampled)
KEEP = 2                  # the best poses per object, by inliers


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
        return cls(rest_from_object, points, cKDTree(points),
                   float(np.median(np.linalg.norm(points[:, :2], axis=1))))


def _turn(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def _fit_2d(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray]:
    """The turn and shift that best move ``source`` (n, 2) onto ``target`` (n, 2)."""
    a, b = source.mean(axis=0), target.mean(axis=0)
    h = (source - a).T @ (target - b)
    angle = float(np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1]))
    return angle, b - _turn(angle) @ a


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
    """``resting_poses`` for a cluster already put in the table's frame."""
    cluster = on_table.points
    start = on_table.centre + 0.5 * resting.radius * on_table.away  # behind the surface
    found = []
    for step in range(YAW_STEPS):
        angle, shift = 2 * np.pi * step / YAW_STEPS, start  # the object's axis at start
        for iteration in range(ICP_ITERATIONS + 1):
            local = np.column_stack([(cluster[:, :2] - shift) @ _turn(angle), cluster[:, 2]])
            dist, index = resting.tree.query(local, k=1, distance_upper_bound=MATCH_DISTANCE_M)
            matched = np.isfinite(dist)
            if iteration == ICP_ITERATIONS or matched.sum() < 5:
                break  # the last query counts the inliers of the pose it ended on
            angle, shift = _fit_2d(resting.points[index[matched], :2], cluster[matched, :2])
        found.append((int((dist < INLIER_DISTANCE_M).sum()), angle, shift))
    found.sort(key=lambda item: -item[0])
    poses = []
    for inliers, angle, shift in found[:KEEP]:
        placed = np.eye(4)
        placed[:2, :2] = _turn(angle)
        placed[:2, 3] = shift
        poses.append((on_table.camera_from_table @ placed @ resting.rest_from_object, inliers))
    return poses
