"""Object segmentation of a stop's merged cloud (Section 4.3.3), in the table frame: keep
points inside the PhotoBench (a cylinder over the turntable), drop those at or below the
turntable plane, then drop small clusters (DBSCAN, Open3D).

The turntable plane is known from the board poses, but a few millimetres of extrinsic error
tilt it in a side camera's cloud, enough to lift the far edge of the board above any fixed
margin. So each view's own table plane is also fitted (RANSAC among its points near z = 0)
and points at or below it are dropped before the stop's views are merged."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d


@dataclass(frozen=True)
class SegmentationParams:
    radius_m: float = 0.25          # the PhotoBench's turntable region
    height_m: float = 0.5
    above_table_m: float = 0.006    # the board and table noise stay below this
    cluster_eps_m: float = 0.008
    min_cluster_fraction: float = 0.02


def above_view_table(points: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """True for points of one view above that view's fitted table plane (all points when
    no plane is found near z = 0)."""
    near = np.flatnonzero(np.abs(points[:, 2]) < 0.02)
    if len(near) < 200:
        return np.ones(len(points), bool)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[near]))
    plane, inliers = cloud.segment_plane(0.003, 3, 200)
    normal, offset = np.asarray(plane[:3]), float(plane[3])
    if len(inliers) < 100 or abs(normal[2]) < 0.95 * np.linalg.norm(normal):
        return np.ones(len(points), bool)
    scale = np.linalg.norm(normal) * np.sign(normal[2])
    height = (points @ normal + offset) / scale
    return height > params.above_table_m


def crop_mask(points: np.ndarray, params: SegmentationParams) -> np.ndarray:
    r = np.hypot(points[:, 0], points[:, 1])
    z = points[:, 2]
    return (r < params.radius_m) & (z > params.above_table_m) & (z < params.height_m)


def cluster_mask(points: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """True for points in clusters holding at least ``min_cluster_fraction`` of them."""
    if len(points) < 10:
        return np.ones(len(points), bool)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    labels = np.asarray(cloud.cluster_dbscan(params.cluster_eps_m, 6))
    keep = np.zeros(len(points), bool)
    if (labels >= 0).any():
        counts = np.bincount(labels[labels >= 0])
        big = np.flatnonzero(counts >= params.min_cluster_fraction * len(points))
        keep = np.isin(labels, big)
    return keep


def segment(points: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """Indices of the object's points."""
    inside = np.flatnonzero(crop_mask(points, params))
    return inside[cluster_mask(points[inside], params)]
