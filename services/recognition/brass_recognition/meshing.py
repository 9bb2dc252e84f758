"""Object mesh construction of Section 2.2.2.1: merge the registered training clouds,
remove the table plane, keep the largest Euclidean cluster and reconstruct a Poisson mesh;
and the projection of that mesh into a view (the training mask and 3-D feature locations)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from .config import TrainingConfig
from .errors import RecognitionInputError
from .geometry import Plane, fit_plane, organized_normals, transform
from .views import IntrinsicsLike, ViewLike


@dataclass(frozen=True)
class MergedCloud:
    points: np.ndarray      # (N, 3) object frame
    normals: np.ndarray     # (N, 3) facing the cameras that saw them


def merge_views(views: Sequence[ViewLike], config: TrainingConfig) -> MergedCloud:
    clouds = o3d.geometry.PointCloud()
    for view in views:
        normals = organized_normals(view.xyz)
        valid = np.isfinite(view.xyz).all(axis=2) & np.isfinite(normals).all(axis=2)
        pose = view.object_from_camera
        part = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
            transform(pose, view.xyz[valid].astype(np.float64))))
        part.normals = o3d.utility.Vector3dVector(normals[valid].astype(np.float64)
                                                  @ pose[:3, :3].T)
        clouds += part.voxel_down_sample(config.merge_voxel_m)
    merged = clouds.voxel_down_sample(config.merge_voxel_m)
    return MergedCloud(np.asarray(merged.points), np.asarray(merged.normals))


def remove_table(cloud: MergedCloud, config: TrainingConfig,
                 rng: np.random.Generator) -> tuple[MergedCloud, Plane | None]:
    """Drop the dominant plane when it is a support (most points on one side of it); the
    support too, its normal pointing to the object's side (None without one)."""
    plane = fit_plane(cloud.points, config.table_distance_m, 300, rng)
    if plane is None or plane.inliers < 0.15 * len(cloud.points):
        return cloud, None
    side = plane.distance(cloud.points)
    off = np.abs(side) >= config.table_distance_m
    if (side[off] > 0).sum() < (side[off] < 0).sum():
        plane = Plane(-plane.normal, -plane.offset, plane.inliers)
        side = -side
    keep = (side > 0) & off
    return MergedCloud(cloud.points[keep], cloud.normals[keep]), plane


def largest_cluster(cloud: MergedCloud, config: TrainingConfig) -> MergedCloud:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    labels = np.asarray(pcd.cluster_dbscan(config.cluster_eps_m, 8))
    if (labels >= 0).sum() == 0:
        raise RecognitionInputError("training views: no object left after removing the table")
    keep = labels == np.bincount(labels[labels >= 0]).argmax()
    return MergedCloud(cloud.points[keep], cloud.normals[keep])


def poisson_mesh(cloud: MergedCloud, config: TrainingConfig) -> tuple[np.ndarray, np.ndarray]:
    """The watertight Poisson surface of ``cloud``, cut back to where the cloud is: what
    Poisson adds across gaps no view saw is not the object's surface."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points))
    pcd.normals = o3d.utility.Vector3dVector(cloud.normals)
    mesh, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        pcd, depth=config.poisson_depth, n_threads=1)  # threads make it vary run to run
    weights = np.asarray(density)
    mesh.remove_vertices_by_mask(weights < np.quantile(weights, 0.03))
    # vertices beyond the cloud's extent are farther than the trim from it: cut here too
    seen = o3d.geometry.PointCloud(mesh.vertices).compute_point_cloud_distance(pcd)
    mesh.remove_vertices_by_mask((np.asarray(seen) > config.mesh_trim_m).tolist())
    return (np.asarray(mesh.vertices, np.float32), np.asarray(mesh.triangles, np.int32))


class MeshProjector:
    """Ray casts one mesh into cameras: which pixels see it and where."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor.from_numpy(vertices.astype(np.float32)),
                                 o3d.core.Tensor.from_numpy(triangles.astype(np.uint32)))

    def hits(self, camera: IntrinsicsLike, object_from_camera: np.ndarray) -> np.ndarray:
        """Object-frame hit points (H, W, 3), NaN where the ray misses the mesh."""
        u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
        dirs = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy,
                         np.ones_like(u, dtype=np.float64)], axis=2)
        dirs_obj = dirs @ object_from_camera[:3, :3].T
        origin = np.broadcast_to(object_from_camera[:3, 3], dirs_obj.shape)
        rays = np.concatenate([origin, dirs_obj], axis=2).astype(np.float32)
        t = self.scene.cast_rays(o3d.core.Tensor.from_numpy(rays))["t_hit"].numpy()
        points = origin + dirs_obj * t[..., None]
        points[~np.isfinite(t)] = np.nan
        return points
