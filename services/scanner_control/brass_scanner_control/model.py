"""3-D model generation (Section 4.3) from the files of a scan, never from the simulator:

1. filter each Carmine depth map for discontinuities (``depth_filter``),
2. back-project with the calibrated depth intrinsics and colour each point from the
   Carmine's colour image (software registration with the calibration),
3. merge a stop's five clouds in the reference frame, then move them into that stop's table
   frame (board pose by ``solvePnP``, refined by plane equalisation),
4. segment the object (``segmentation``), write the per-view clouds,
5. merge all stops, estimate normals facing the cameras they were seen from,
6. Poisson reconstruction (Open3D) of those points and the object's contact face on the
   turntable (``underside``: no camera sees the underside), trimmed where the point density
   is low above the lowest observed point, and kept above the turntable plane,
7. a segmentation mask per view by ray casting the mesh from each calibrated camera.
Each stage's time is reported.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import cv2
import numpy as np
import open3d as o3d

from . import camera_model as cm
from .calibration_model import RigCalibration
from .depth_filter import DiscontinuityRule, FilterPreset, filter_depth
from .errors import LayoutError, ScanInputError
from .formats import units_to_depth
from .layout import (
    CANONS,
    MERGED_CLOUD,
    REFERENCE,
    ObjectReader,
    ObjectWriter,
    cloud_path,
)
from .segmentation import SegmentationParams, above_view_table, segment
from .table_poses import TURNTABLE_BOARD, TablePoses, detect_table_poses
from .underside import UndersideParams, underside

Progress = Callable[[float, str], None]
MASK_TRIANGLES = 10_000


@dataclass
class ModelParams:
    filter_rule: DiscontinuityRule = field(default_factory=lambda: FilterPreset.SOURCE.rule)
    segmentation: SegmentationParams = field(default_factory=SegmentationParams)
    voxel_m: float = 0.001
    poisson_depth: int = 8
    density_quantile: float = 0.03
    # None leaves the underside to Poisson alone (open, as trimming leaves it).
    underside: UndersideParams | None = field(default_factory=UndersideParams)
    equalize: bool = True
    masks: bool = True


@dataclass
class ModelResult:
    vertices: np.ndarray
    triangles: np.ndarray
    points: np.ndarray
    colors: np.ndarray
    stages: dict[str, float]
    views: int
    table: TablePoses

    def stage_table(self) -> str:
        total = sum(self.stages.values())
        lines = [f"{'stage':34s} {'s':>8s}"]
        lines += [f"{name:34s} {secs:8.2f}" for name, secs in self.stages.items()]
        lines.append(f"{'total':34s} {total:8.2f}")
        return "\n".join(lines)


class _Stages:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start


@dataclass
class _ViewCloud:
    points: np.ndarray   # reference frame
    colors: np.ndarray   # uint8
    camera: str


def depth_cloud(units: np.ndarray, cal: RigCalibration, carmine: str,
                rule: DiscontinuityRule, rgb: np.ndarray | None, view: str) -> _ViewCloud:
    """One Carmine view as filtered, coloured points in the reference frame."""
    dep = cal.depth[carmine]
    if units.shape != (dep.height, dep.width) and dep.width:
        raise LayoutError(f"{view}: depth map is {units.shape[1]}x{units.shape[0]}, the "
                          f"calibration says {dep.width}x{dep.height}")
    depth = filter_depth(units_to_depth(units, dep.depth_scale, dep.depth_bias), rule)
    v, u = np.nonzero(np.isfinite(depth))
    z = depth[v, u]
    K = dep.depth_K
    pts = np.column_stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
    ref = cm.apply(np.linalg.inv(dep.H_ir_from_ref), pts)
    colors = np.full((len(ref), 3), 128, np.uint8)
    if rgb is not None and carmine in cal.cameras:
        cam = cal.cameras[carmine]
        in_cam = cm.apply(cam.H_from_ref, ref)
        uv = cm.project(in_cam, cm.pack_intrinsics(cam.K, cam.d))
        col, row = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
        inside = (col >= 0) & (row >= 0) & (col < rgb.shape[1]) & (row < rgb.shape[0])
        colors[inside] = rgb[row[inside], col[inside]]
    return _ViewCloud(ref, colors, carmine)


def camera_centre_ref(H_from_ref: np.ndarray) -> np.ndarray:
    return -H_from_ref[:3, :3].T @ H_from_ref[:3, 3]


def build_model(reader: ObjectReader, writer: ObjectWriter | None,
                params: ModelParams | None = None,
                progress: Progress | None = None) -> ModelResult:
    """Run the whole of Section 4.3 on the object ``reader`` reads; writes the poses, clouds,
    mesh and masks through ``writer`` when given."""
    params = params or ModelParams()
    report = progress or (lambda fraction, message: None)
    stages = _Stages()
    with stages.stage("read calibration, find views"):
        cal = reader.calibration()
        angles = reader.angles(REFERENCE)
        if not angles:
            raise LayoutError(f"{reader.store.describe('.')}: no {REFERENCE}_<angle>.h5 or "
                              ".jpg views")
        carmines = sorted(cal.depth)
    with stages.stage("turntable poses + plane equalisation"):
        table = detect_table_poses(reader, cal.cameras[REFERENCE], angles, TURNTABLE_BOARD,
                                   params.equalize)
    all_points, all_colors, all_eyes = [], [], []
    views = 0
    for index, angle in enumerate(angles):
        H_table = table.poses[angle].H_table_from_ref
        stop_points, stop_colors, stop_eyes, stop_cams = [], [], [], []
        for carmine in carmines:
            with stages.stage("read views"):
                units = reader.depth_units(carmine, angle)
                rgb = reader.rgb(carmine, angle) if carmine in cal.cameras else None
            with stages.stage("filter + back-project + colour"):
                view = depth_cloud(units, cal, carmine, params.filter_rule, rgb,
                                   reader.store.describe(f"{carmine}_{angle}.h5"))
                pts = cm.apply(H_table, view.points)
            with stages.stage("segment stops"):
                above = above_view_table(pts, params.segmentation)
                pts, colors = pts[above], view.colors[above]
                eye = cm.apply(H_table, camera_centre_ref(cal.depth[carmine].H_ir_from_ref)
                               [None])[0]
            stop_points.append(pts)
            stop_colors.append(colors)
            stop_eyes.append(np.broadcast_to(eye, pts.shape))
            stop_cams.append(np.full(len(pts), carmines.index(carmine)))
            views += 1
        with stages.stage("segment stops"):
            merged = np.concatenate(stop_points)
            keep = segment(merged, params.segmentation)
            cams = np.concatenate(stop_cams)[keep]
            pts, cols = merged[keep], np.concatenate(stop_colors)[keep]
            eyes = np.concatenate(stop_eyes)[keep]
        if writer is not None:
            with stages.stage("write poses + clouds"):
                writer.table_pose(angle, table.poses[angle])
                for i, carmine in enumerate(carmines):
                    sel = cams == i
                    writer.cloud(cloud_path(carmine, angle), pts[sel], cols[sel])
        all_points.append(pts)
        all_colors.append(cols)
        all_eyes.append(eyes)
        report(0.7 * (index + 1) / len(angles), f"stop {index + 1}/{len(angles)}")
    points = np.concatenate(all_points)
    colors = np.concatenate(all_colors)
    if len(points) < 100:
        raise ScanInputError(f"{reader.store.describe('.')}: only {len(points)} object points "
                             "survived segmentation; is there an object on the turntable?")
    with stages.stage("merge + normals"):
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        cloud.colors = o3d.utility.Vector3dVector(colors / 255.0)
        cloud.normals = o3d.utility.Vector3dVector(np.concatenate(all_eyes) - points)
        cloud = cloud.voxel_down_sample(params.voxel_m)
        towards = np.asarray(cloud.normals).copy()
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(0.006, 30))
        normals = np.asarray(cloud.normals)
        flip = np.einsum("ij,ij->i", normals, towards) < 0
        normals[flip] *= -1
        cloud.normals = o3d.utility.Vector3dVector(normals)
    report(0.75, "Poisson reconstruction")
    with stages.stage("Poisson reconstruction"):
        vertices, triangles = poisson_mesh(np.asarray(cloud.points),
                                           np.asarray(cloud.normals), points, params)
    merged_points = np.asarray(cloud.points)
    merged_colors = np.round(np.asarray(cloud.colors) * 255).astype(np.uint8)
    if writer is not None:
        with stages.stage("write merged cloud + mesh"):
            c, n = table.circle.center, table.circle.normal
            writer.turntable(c, n)
            writer.cloud(MERGED_CLOUD, merged_points, merged_colors)
            writer.mesh(vertices, triangles)
        if params.masks:
            with stages.stage("masks"):
                write_masks(writer, cal, table, angles, vertices, triangles,
                            lambda f: report(0.8 + 0.2 * f, "masks"))
    report(1.0, "model done")
    return ModelResult(vertices, triangles, merged_points, merged_colors, stages.seconds,
                       views, table)


def poisson_mesh(samples: np.ndarray, normals: np.ndarray, points: np.ndarray,
                 params: ModelParams) -> tuple[np.ndarray, np.ndarray]:
    """Poisson mesh (vertices, triangles) of the oriented ``samples`` (table frame), closed
    underneath on the turntable, cropped to the bounds of the object's ``points``."""
    observed_from = -np.inf
    if params.underside is not None:
        contact = underside(samples, normals, params.voxel_m, params.underside)
        observed_from = contact.observed_from_m
        face = contact.contact_points
        samples = np.concatenate([samples, face])
        normals = np.concatenate([normals, np.tile([0.0, 0.0, -1.0], (len(face), 1))])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(samples))
    cloud.normals = o3d.utility.Vector3dVector(normals)
    # one thread: Open3D's multi-threaded Poisson now and then crashes the process with a
    # segmentation fault on a loaded machine (isl-org/Open3D issues 6828, 7229)
    mesh, density_vector = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        cloud, depth=params.poisson_depth, n_threads=1)
    density = np.asarray(density_vector)
    # Low density marks surface Poisson invented far from the points. Below the lowest
    # observed point every vertex is invented, from the contact face: trimming there would
    # reopen the underside, so only the observed part is trimmed.
    observed = np.asarray(mesh.vertices)[:, 2] >= observed_from
    if observed.any():
        cut = np.quantile(density[observed], params.density_quantile)
        mesh.remove_vertices_by_mask(observed & (density < cut))
    lo, hi = points.min(axis=0), points.max(axis=0)
    margin = 0.01 * (hi - lo)
    floor = lo - margin
    if params.underside is not None:
        floor[2] = lo[2] - (hi[2] - lo[2])   # the clamp below bounds it, not the crop
    mesh = mesh.crop(o3d.geometry.AxisAlignedBoundingBox(floor, hi + margin))
    vertices = np.asarray(mesh.vertices).copy()
    if params.underside is not None:
        # Poisson's contact face wavers about the plane; the object rests on it.
        vertices[:, 2] = np.maximum(vertices[:, 2], 0.0)
    return vertices, np.asarray(mesh.triangles)


def _mask_cameras(cal: RigCalibration) -> list[str]:
    return [c for c in (*CANONS, *sorted(cal.depth)) if c in cal.cameras]


def render_mask(vertices_cam: np.ndarray, triangles: np.ndarray, intrinsics: np.ndarray,
                width: int, height: int) -> np.ndarray:
    """True where the mesh covers the camera's image: the union of its projected triangles
    (a mask needs no visibility order), filled by OpenCV at 1/8 px precision."""
    in_front = vertices_cam[:, 2] > 1e-3
    tris = triangles[in_front[triangles].all(axis=1)]
    uv = cm.project(vertices_cam, intrinsics)
    shift = 3
    polygons = np.round(uv[tris] * (1 << shift)).astype(np.int32)
    mask = np.zeros((height, width), np.uint8)
    cv2.fillPoly(mask, list(polygons), 1, lineType=cv2.LINE_8, shift=shift)
    return mask.astype(bool)


def write_masks(writer: ObjectWriter, cal: RigCalibration, table: TablePoses,
                angles: list[int], vertices: np.ndarray, triangles: np.ndarray,
                progress: Callable[[float], None]) -> None:
    if len(triangles) > MASK_TRIANGLES:
        # Filling 10^5 small triangles per view costs more than the masks are worth; a
        # quadric-decimated copy moves the outline by about a pixel.
        coarse = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(vertices),
            o3d.utility.Vector3iVector(triangles)).simplify_quadric_decimation(MASK_TRIANGLES)
        vertices, triangles = np.asarray(coarse.vertices), np.asarray(coarse.triangles)
    cameras = _mask_cameras(cal)
    for index, angle in enumerate(angles):
        H_table = table.poses[angle].H_table_from_ref
        for name in cameras:
            cam = cal.cameras[name]
            if not cam.width:
                continue
            H_cam_from_table = cam.H_from_ref @ np.linalg.inv(H_table)
            writer.mask(name, angle, render_mask(cm.apply(H_cam_from_table, vertices),
                                                 triangles, cm.pack_intrinsics(cam.K, cam.d),
                                                 cam.width, cam.height))
        progress((index + 1) / len(angles))
