"""The baseline a user would otherwise pick for tabletop instance recognition: geometry only,
from Open3D's registration pipeline (Rusu et al. 2009, FPFH; Zhou et al. 2016, ICP).

Per scene (the same organized cloud the service takes):

1. the table is the highest RANSAC plane whose normal is within ``gravity_angle_deg`` of the
   gravity vector (the largest plane when the cloud carries no gravity);
2. points 1-40 cm above it, within ``max_range`` of the camera and inside its outline (the
   convex hull of the plane's points, as PCL's polygonal prism does) are split into
   clusters by DBSCAN; clusters wider than any object are dropped;
3. each cluster is registered against each library model by FPFH features + RANSAC, then
   refined by point-to-plane ICP (the best of ``ransac_restarts`` runs); the model that
   explains the largest fraction of the cluster's points (ICP fitness) wins, and is
   reported when that fraction reaches ``accept_fitness``. A label is reported at most
   once per scene, from its best cluster.

A model's cloud is the merge of its training views' object points, brought into the object
frame by each view's pose and voxel-downsampled.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d
from scipy.spatial import Delaunay

from brass import PointCloud

from .scenes import TrainingView

_reg = o3d.pipelines.registration


class BaselineInputError(ValueError):
    """A scene the baseline cannot read (named input, what was expected)."""


@dataclass(frozen=True)
class BaselineConfig:
    voxel: float = 0.005                 # metres
    max_range: float = 1.6               # working range of the sensor (a pass-through)
    plane_distance: float = 0.01
    gravity_angle_deg: float = 20.0
    min_plane_fraction: float = 0.1      # of the points: smaller planes are not tables
    min_height: float = 0.01
    max_height: float = 0.4
    cluster_eps: float = 0.015
    min_cluster_points: int = 30         # after downsampling
    max_cluster_extent: float = 0.5
    ransac_iterations: int = 50_000
    ransac_confidence: float = 0.999
    ransac_restarts: int = 2             # RANSAC + ICP runs per cluster and model; best kept
    icp_distance: float = 0.01
    accept_fitness: float = 0.6
    seed: int = 0


@dataclass(frozen=True)
class ModelCloud:
    label: str
    cloud: o3d.geometry.PointCloud       # object frame, with normals
    features: o3d.pipelines.registration.Feature


@dataclass(frozen=True)
class BaselineDetection:
    label: str
    pose: np.ndarray                     # 4×4 object in camera
    score: float                         # ICP fitness of the cluster against the model


def _with_features(cloud: o3d.geometry.PointCloud, voxel: float) -> _reg.Feature:
    compute: Any = _reg.compute_fpfh_feature   # its stubs make the optional indices required
    return compute(
        cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel, max_nn=100))


def _oriented_cloud(points: np.ndarray, voxel: float) -> o3d.geometry.PointCloud:
    """Camera-frame points with normals facing the camera."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    cloud = cloud.voxel_down_sample(voxel)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.5 * voxel, max_nn=30))
    cloud.orient_normals_towards_camera_location(np.zeros(3))
    return cloud


def model_cloud(label: str, views: Sequence[TrainingView], voxel: float = 0.005) -> ModelCloud:
    """The merged cloud of ``views`` (object points only) in the object frame."""
    merged = o3d.geometry.PointCloud()
    for view in views:
        points = view.points[view.mask]
        points = points[np.isfinite(points).all(axis=1)]
        if len(points) < 10:
            continue
        cloud = _oriented_cloud(points, voxel)
        cloud.transform(np.linalg.inv(view.camera_from_object))
        merged += cloud
    if not len(merged.points):
        raise BaselineInputError(f"object {label!r}: its training views show no object "
                                 "points")
    merged = merged.voxel_down_sample(voxel)
    return ModelCloud(label, merged, _with_features(merged, voxel))


def _scene_points(cloud: PointCloud) -> tuple[np.ndarray, np.ndarray | None]:
    if not isinstance(cloud, PointCloud):
        raise BaselineInputError(f"input 'point_cloud': expected PointCloud, got "
                                 f"{type(cloud).__name__}")
    if not cloud.organized:
        raise BaselineInputError("input 'point_cloud': expected an organized cloud (H×W×3), "
                                 f"got an unorganized one of {len(cloud)} points")
    xyz = np.asarray(cloud.xyz, np.float64).reshape(-1, 3)
    finite = xyz[np.isfinite(xyz).all(axis=1)]
    if len(finite) < 100:
        raise BaselineInputError(f"input 'point_cloud': only {len(finite)} points have "
                                 "depth; a scene needs a visible table")
    gravity = None if cloud.gravity is None else np.asarray(cloud.gravity, np.float64)
    if gravity is not None:
        gravity = gravity / np.linalg.norm(gravity)
    return finite, gravity


def _plane_axes(normal: np.ndarray) -> np.ndarray:
    """Two unit vectors spanning the plane of ``normal`` (2×3)."""
    helper = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    first = np.cross(normal, helper)
    first /= np.linalg.norm(first)
    return np.stack([first, np.cross(normal, first)])


class FpfhBaseline:
    """FPFH + RANSAC + ICP against every library model, per cluster above the table."""

    def __init__(self, models: Mapping[str, ModelCloud],
                 config: BaselineConfig | None = None) -> None:
        if not models:
            raise BaselineInputError("the baseline needs at least one library model")
        self.models = dict(models)
        self.config = config or BaselineConfig()

    @classmethod
    def from_training_views(cls, objects: Mapping[str, Sequence[TrainingView]],
                            config: BaselineConfig | None = None) -> FpfhBaseline:
        config = config or BaselineConfig()
        return cls({label: model_cloud(label, views, config.voxel)
                    for label, views in objects.items()}, config)

    # -- segmentation
    def table_plane(self, points: np.ndarray, gravity: np.ndarray | None,
                    ) -> tuple[np.ndarray, np.ndarray]:
        """(a, b, c, d) with the unit normal pointing up (height = n·x + d), and the
        plane's inlier points."""
        c = self.config
        rest = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(
            c.voxel)
        best: tuple[float, np.ndarray, np.ndarray] | None = None
        enough = max(50, int(c.min_plane_fraction * len(rest.points)))
        for _ in range(4):
            if len(rest.points) < enough:
                break
            plane, inliers = rest.segment_plane(c.plane_distance, 3, 500)
            if len(inliers) < enough:
                break
            plane = np.asarray(plane, np.float64)
            plane /= np.linalg.norm(plane[:3])
            on_plane = np.asarray(rest.points)[inliers]
            rest = rest.select_by_index(inliers, invert=True)
            if gravity is None:   # the largest plane, its normal towards the camera
                return (plane if plane[3] > 0 else -plane), on_plane
            if plane[:3] @ gravity > 0:
                plane = -plane
            if np.degrees(np.arccos(np.clip(-plane[:3] @ gravity, -1, 1))) > (
                    c.gravity_angle_deg):
                continue
            height = float(-(on_plane @ gravity).mean())
            if best is None or height > best[0]:
                best = (height, plane, on_plane)
        if best is None:
            raise BaselineInputError("input 'point_cloud': no table plane found (no plane "
                                     "agrees with the gravity vector)")
        return best[1], best[2]

    def clusters(self, points: np.ndarray, plane: np.ndarray,
                 table: np.ndarray) -> list[np.ndarray]:
        """Clusters of the points above the table's outline (its inliers' convex hull)."""
        c = self.config
        height = points @ plane[:3] + plane[3]
        near = np.linalg.norm(points, axis=1) < c.max_range
        above = points[(height > c.min_height) & (height < c.max_height) & near]
        if len(above) < c.min_cluster_points:
            return []
        axes = _plane_axes(plane[:3])
        outline = Delaunay(table @ axes.T)
        above = above[outline.find_simplex(above @ axes.T) >= 0]
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above)).voxel_down_sample(
            c.voxel)
        labels = np.asarray(cloud.cluster_dbscan(c.cluster_eps, 5))
        kept = np.asarray(cloud.points)
        out = []
        for k in range(labels.max() + 1 if len(labels) else 0):
            part = kept[labels == k]
            extent = np.ptp(part, axis=0).max() if len(part) else 0.0
            if len(part) >= c.min_cluster_points and extent <= c.max_cluster_extent:
                out.append(part)
        return out

    # -- registration
    def register(self, part: np.ndarray, model: ModelCloud) -> tuple[float, float, np.ndarray]:
        """(fitness, rmse, model_from_camera) of a cluster against one model: the best of
        ``ransac_restarts`` RANSAC + ICP runs. One run alone misses now and then (RANSAC
        stops at its confidence with a wrong registration): on a test scene of two
        objects, one of five seeds lost an object."""
        c = self.config
        source = _oriented_cloud(part, c.voxel)
        features = _with_features(source, c.voxel)
        distance = 1.5 * c.voxel
        runs = []
        for _ in range(max(1, c.ransac_restarts)):
            coarse = _reg.registration_ransac_based_on_feature_matching(
                source, model.cloud, features, model.features, False, distance,
                _reg.TransformationEstimationPointToPoint(False), 3,
                [_reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
                 _reg.CorrespondenceCheckerBasedOnDistance(distance)],
                _reg.RANSACConvergenceCriteria(c.ransac_iterations, c.ransac_confidence))
            fine = _reg.registration_icp(source, model.cloud, c.icp_distance,
                                         coarse.transformation,
                                         _reg.TransformationEstimationPointToPlane())
            runs.append((float(fine.fitness), float(fine.inlier_rmse),
                         np.asarray(fine.transformation)))
        return max(runs, key=lambda run: (run[0], -run[1]))

    def detect(self, cloud: PointCloud) -> list[BaselineDetection]:
        # seeded, but Open3D's feature RANSAC runs on several threads: a run's answers
        # still vary a little from the one before (single-object F 0.85-0.95 in 3 runs)
        o3d.utility.random.seed(self.config.seed)
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            return self._detect(cloud)

    def _detect(self, cloud: PointCloud) -> list[BaselineDetection]:
        points, gravity = _scene_points(cloud)
        plane, table = self.table_plane(points, gravity)
        best: dict[str, BaselineDetection] = {}
        for part in self.clusters(points, plane, table):
            fits = [(self.register(part, model), label) for label, model in self.models.items()]
            (fitness, _, model_from_camera), label = max(fits, key=lambda f: (f[0][0],
                                                                              -f[0][1]))
            if fitness < self.config.accept_fitness:
                continue
            if label not in best or fitness > best[label].score:
                best[label] = BaselineDetection(label, np.linalg.inv(model_from_camera),
                                                fitness)
        return sorted(best.values(), key=lambda d: -d.score)
