"""Synthetic RGB-D rendering on the CPU (contract 9 of DESIGN.md): the one renderer behind the
recognition benchmark's scenes and the simulated scanner.

Depth comes from ray casting (Open3D's ``RaycastingScene``, Embree underneath); colour is the
hit triangle's texture sampled in numpy at the barycentric UV, shaded Lambertian. Conventions:

- the camera frame is OpenCV's: x right, y down, z forward; poses are 4×4 ``world_from_camera``
  (and ``world_from_object``) matrices;
- pixel ``(u, v)`` (column, row) has its centre at the integer coordinates, so a point
  ``(x, y, z)`` projects to ``u = fx·x/z + cx``, ``v = fy·y/z + cy``, and ``backproject`` is the
  exact inverse of that;
- ``depth`` is the z coordinate in the camera frame (distance along the optical axis), not the
  distance along the ray;
- ``TexturedMesh.triangle_uvs`` count v from the **top** row of the texture image (texture
  row = v·height, as numpy indexes an image). OBJ files count v from the bottom row, and the
  scans in ``shared/data/objects/`` follow the OBJ rule: rendered with v from the top their
  UVs land on scattered patches and the black margin of the texture atlas, with v from the
  bottom the labels read correctly (``test_render`` checks this on a real scan), so
  ``from_folder`` flips v by default.

``kinect_depth_noise`` turns an ideal depth map into a structured-light one (Khoshelham and
Elberink 2012): noise and quantisation in disparity, so the axial error grows with z², and
holes at depth discontinuities.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d

from brass import ValidationError

from .errors import MeshFolderError
from .meshes import TEXTURE_NAMES, locate

BACKGROUND = -1          # instance id of pixels that hit nothing


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera of ``width``×``height`` pixels (no distortion)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (self.fx > 0 and self.fy > 0):
            raise ValidationError(f"Intrinsics: fx and fy must be positive, got "
                                  f"{self.fx}, {self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise ValidationError(f"Intrinsics: width and height must be positive, got "
                                  f"{self.width}×{self.height}")

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> Intrinsics:
        """The same camera at ``factor`` times the resolution (pixel centres kept)."""
        if not factor > 0:
            raise ValidationError(f"Intrinsics.scaled: factor must be positive, got {factor}")
        return Intrinsics(self.fx * factor, self.fy * factor, (self.cx + 0.5) * factor - 0.5,
                          (self.cy + 0.5) * factor - 0.5, max(1, round(self.width * factor)),
                          max(1, round(self.height * factor)))

    @classmethod
    def kinect(cls, width: int = 640, height: int = 480) -> Intrinsics:
        """The Kinect v1 colour camera's nominal intrinsics, scaled to ``width``."""
        full = cls(525.0, 525.0, 319.5, 239.5, 640, 480)
        if (width, height) == (640, 480):
            return full
        if width * 480 != height * 640:
            raise ValidationError(f"Intrinsics.kinect: {width}×{height} is not 4:3")
        return full.scaled(width / 640)


class UVOrigin(str, Enum):
    """Which texture row a file's texture coordinate v = 0 names."""

    TOP = "top"
    BOTTOM = "bottom"        # the OBJ specification, and the scans in shared/data/objects/


@dataclass
class TexturedMesh:
    """A triangle mesh in metres with per-corner texture coordinates (v from the top row)."""

    vertices: np.ndarray                     # (N, 3) float64
    triangles: np.ndarray                    # (M, 3) int32
    triangle_uvs: np.ndarray | None = None   # (M, 3, 2) float32
    texture: np.ndarray | None = None        # (H, W, 3) uint8
    color: np.ndarray = field(default_factory=lambda: np.array([180, 180, 180], np.uint8))

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.triangles = np.ascontiguousarray(self.triangles, dtype=np.int32)
        self.color = np.asarray(self.color, dtype=np.uint8).reshape(3)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValidationError(f"TexturedMesh.vertices: expected (N, 3), got "
                                  f"{self.vertices.shape}")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3 or not len(self.triangles):
            raise ValidationError(f"TexturedMesh.triangles: expected (M, 3) with M > 0, got "
                                  f"{self.triangles.shape}")
        if self.triangles.min() < 0 or self.triangles.max() >= len(self.vertices):
            raise ValidationError("TexturedMesh.triangles: index out of range of the "
                                  f"{len(self.vertices)} vertices")
        if self.texture is not None:
            self.texture = np.ascontiguousarray(self.texture, dtype=np.uint8)
            if self.texture.ndim != 3 or self.texture.shape[2] != 3:
                raise ValidationError(f"TexturedMesh.texture: expected (H, W, 3) uint8, got "
                                      f"{self.texture.shape}")
            if self.triangle_uvs is None:
                raise ValidationError("TexturedMesh: a texture needs triangle_uvs")
        if self.triangle_uvs is not None:
            self.triangle_uvs = np.ascontiguousarray(self.triangle_uvs, dtype=np.float32)
            if self.triangle_uvs.shape != (len(self.triangles), 3, 2):
                raise ValidationError(f"TexturedMesh.triangle_uvs: expected "
                                      f"({len(self.triangles)}, 3, 2), got "
                                      f"{self.triangle_uvs.shape}")

    # -- constructors
    @classmethod
    def from_folder(cls, path: Path | str,
                    uv_origin: UVOrigin = UVOrigin.BOTTOM) -> TexturedMesh:
        """``textured.obj`` and its texture map from a mesh folder (the layouts of
        ``brass_datasets.meshes``); ``uv_origin`` is the file's v convention."""
        folder = locate(Path(path))
        loaded = o3d.io.read_triangle_mesh(folder.visual, enable_post_processing=False)
        triangles = np.asarray(loaded.triangles)
        if not len(triangles):
            raise MeshFolderError(f"{folder.visual}: no triangles could be read")
        uvs = np.asarray(loaded.triangle_uvs, dtype=np.float32)
        texture = _read_texture(folder.directory)
        if len(uvs) != 3 * len(triangles):
            if texture is not None:
                raise MeshFolderError(f"{folder.visual}: has a texture map but no texture "
                                      "coordinates for every triangle corner")
            return cls(np.asarray(loaded.vertices), triangles)
        uvs = uvs.reshape(-1, 3, 2)
        if uv_origin is UVOrigin.BOTTOM:
            uvs[..., 1] = 1.0 - uvs[..., 1]
        return cls(np.asarray(loaded.vertices), triangles, uvs, texture)

    @classmethod
    def plane(cls, width: float, height: float, texture: np.ndarray | None = None,
              color: Any = (200, 200, 200)) -> TexturedMesh:
        """A ``width``×``height`` rectangle in the object's z = 0 plane, centred, facing +z;
        the texture's top row lies along +y and its left column along -x."""
        w, h = width / 2, height / 2
        vertices = np.array([[-w, -h, 0], [w, -h, 0], [w, h, 0], [-w, h, 0]], np.float64)
        triangles = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
        corner_uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)
        uvs = corner_uv[triangles] if texture is not None else None
        return cls(vertices, triangles, uvs, texture, np.asarray(color, np.uint8))

    @classmethod
    def box(cls, extents: Any, color: Any = (180, 180, 180)) -> TexturedMesh:
        """An axis-aligned box centred on the object's origin, faces wound outwards."""
        e = np.asarray(extents, np.float64).reshape(3) / 2
        if not (e > 0).all():
            raise ValidationError(f"TexturedMesh.box: extents must be positive, got {2 * e}")
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)],
                           np.float64) * e
        quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
                 (1, 5, 7, 3)]
        triangles = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))],
                             np.int32)
        return cls(corners, triangles, color=np.asarray(color, np.uint8))

    @staticmethod
    def chessboard(squares: tuple[int, int] = (8, 8), pixels_per_square: int = 16,
                   colors: tuple[Any, Any] = ((30, 30, 30), (225, 225, 225))) -> np.ndarray:
        """A chessboard texture image (rows × columns squares), top-left square dark."""
        rows, cols = squares
        r = np.arange(rows * pixels_per_square) // pixels_per_square
        c = np.arange(cols * pixels_per_square) // pixels_per_square
        odd = (r[:, None] + c[None, :]) % 2
        return np.where(odd[..., None] == 0, np.asarray(colors[0], np.uint8),
                        np.asarray(colors[1], np.uint8))

    # -- geometry
    def transformed(self, matrix: np.ndarray) -> np.ndarray:
        """The vertices moved by the 4×4 ``matrix``."""
        return self.vertices @ matrix[:3, :3].T + matrix[:3, 3]

    @property
    def extents(self) -> np.ndarray:
        return np.asarray(self.vertices.max(axis=0) - self.vertices.min(axis=0))


def _read_texture(directory: Path) -> np.ndarray | None:
    import cv2

    for name in TEXTURE_NAMES:
        path = directory / name
        if path.is_file():
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise MeshFolderError(f"{path}: cannot decode the texture image")
            return np.ascontiguousarray(image[..., ::-1])
    return None


@dataclass(frozen=True)
class Lighting:
    """One directional light plus ambient light: a surface of albedo ``c`` and normal ``n``
    shows ``c·intensity·(ambient + diffuse·max(0, -n·direction))``. ``direction_world`` is
    the direction the light *travels* (``(0, 0, -1)`` is light falling straight down on a
    z-up world)."""

    direction_world: Any
    ambient: float = 0.35
    diffuse: float = 0.65
    intensity: float = 1.0

    def unit_direction(self) -> np.ndarray:
        d = np.asarray(self.direction_world, np.float64).reshape(3)
        norm = float(np.linalg.norm(d))
        if not norm > 0:
            raise ValidationError("Lighting.direction_world: must be a non-zero 3-vector")
        return d / norm


@dataclass
class Render:
    rgb: np.ndarray          # (H, W, 3) uint8
    depth: np.ndarray        # (H, W) float32, metres along z, NaN where nothing was hit
    instance: np.ndarray     # (H, W) int32, BACKGROUND where nothing was hit
    normals: np.ndarray      # (H, W, 3) float32, camera frame, facing the camera; NaN off


@dataclass
class _Placed:
    mesh: TexturedMesh
    world_from_object: np.ndarray
    instance_id: int


def _check_pose(matrix: Any, name: str) -> np.ndarray:
    pose = np.asarray(matrix, np.float64)
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValidationError(f"{name}: expected a finite 4×4 matrix, got shape {pose.shape}")
    rotation = pose[:3, :3]
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-5) or np.linalg.det(
            rotation) < 0:
        raise ValidationError(f"{name}: the upper-left 3×3 block is not a rotation")
    return pose


class Scene:
    """Meshes placed in a world; ``render`` casts one ray per pixel through them."""

    def __init__(self) -> None:
        self._placed: list[_Placed] = []
        self._raycaster: o3d.t.geometry.RaycastingScene | None = None

    def add(self, mesh: TexturedMesh, world_from_object: Any,
            instance_id: int | None = None) -> int:
        """Place ``mesh``; returns its instance id (its index when none is given)."""
        pose = _check_pose(world_from_object, "Scene.add: world_from_object")
        ident = len(self._placed) if instance_id is None else int(instance_id)
        if ident < 0:
            raise ValidationError(f"Scene.add: instance_id must be >= 0 ({BACKGROUND} is the "
                                  f"background), got {ident}")
        self._placed.append(_Placed(mesh, pose, ident))
        self._raycaster = None
        return ident

    def __len__(self) -> int:
        return len(self._placed)

    def _scene(self) -> o3d.t.geometry.RaycastingScene:
        if self._raycaster is None:
            raycaster = o3d.t.geometry.RaycastingScene()
            for placed in self._placed:
                vertices = placed.mesh.transformed(placed.world_from_object).astype(np.float32)
                triangles = placed.mesh.triangles.astype(np.uint32)
                raycaster.add_triangles(o3d.core.Tensor.from_numpy(vertices),
                                        o3d.core.Tensor.from_numpy(triangles))
            self._raycaster = raycaster
        return self._raycaster

    def render(self, intrinsics: Intrinsics, world_from_camera: Any,
               lighting: Lighting | None = None) -> Render:
        pose = _check_pose(world_from_camera, "Scene.render: world_from_camera")
        h, w = intrinsics.height, intrinsics.width
        if not self._placed:
            return _empty_render(h, w)
        rotation = pose[:3, :3].astype(np.float32)
        camera_dirs = _camera_rays(intrinsics)
        rays = np.empty((h * w, 6), np.float32)
        rays[:, :3] = pose[:3, 3]
        rays[:, 3:] = camera_dirs @ rotation.T
        hits = self._scene().cast_rays(o3d.core.Tensor.from_numpy(rays))
        t = hits["t_hit"].numpy()
        idx = np.flatnonzero(np.isfinite(t))
        geometry = hits["geometry_ids"].numpy()[idx]
        primitive = hits["primitive_ids"].numpy()[idx].astype(np.int64)
        bary = hits["primitive_uvs"].numpy()[idx]
        normals = hits["primitive_normals"].numpy()[idx] @ rotation
        away = np.einsum("ij,ij->i", normals, camera_dirs[idx]) > 0
        normals[away] *= -1
        albedo = np.empty((len(idx), 3), np.float32)
        instance = np.full(h * w, BACKGROUND, np.int32)
        for index, placed in enumerate(self._placed):
            sel = np.flatnonzero(geometry == index)
            if len(sel):
                instance[idx[sel]] = placed.instance_id
                albedo[sel] = _surface_colour(placed.mesh, primitive[sel], bary[sel])
        if lighting is not None:
            light_cam = (pose[:3, :3].T @ lighting.unit_direction()).astype(np.float32)
            lambert = np.clip(-(normals @ light_cam), 0.0, None)
            albedo *= (lighting.intensity * (lighting.ambient + lighting.diffuse * lambert)
                       )[:, None]
        rgb = np.zeros((h * w, 3), np.uint8)
        rgb[idx] = np.clip(np.rint(albedo), 0, 255).astype(np.uint8)
        depth = np.full(h * w, np.nan, np.float32)
        depth[idx] = t[idx]
        normals_image = np.full((h * w, 3), np.nan, np.float32)
        normals_image[idx] = normals
        return Render(rgb.reshape(h, w, 3), depth.reshape(h, w), instance.reshape(h, w),
                      normals_image.reshape(h, w, 3))


@functools.lru_cache(maxsize=16)
def _camera_rays(intrinsics: Intrinsics) -> np.ndarray:
    """(H·W, 3) ray directions in the camera frame with unit z, so that the hit distance
    along a ray is the depth itself."""
    u, v = np.meshgrid(np.arange(intrinsics.width, dtype=np.float64),
                       np.arange(intrinsics.height, dtype=np.float64))
    dirs = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                     np.ones_like(u)], -1).reshape(-1, 3).astype(np.float32)
    dirs.flags.writeable = False
    return dirs


def _empty_render(h: int, w: int) -> Render:
    return Render(np.zeros((h, w, 3), np.uint8), np.full((h, w), np.nan, np.float32),
                  np.full((h, w), BACKGROUND, np.int32), np.full((h, w, 3), np.nan, np.float32))


def _surface_colour(mesh: TexturedMesh, triangles: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Texture colour at barycentric ``bary`` (Embree's: p = (1-a-b)·p0 + a·p1 + b·p2)."""
    if mesh.texture is None or mesh.triangle_uvs is None:
        return np.broadcast_to(mesh.color.astype(np.float32), (len(triangles), 3))
    corners = mesh.triangle_uvs[triangles]                           # (K, 3, 2)
    a, b = bary[:, 0:1], bary[:, 1:2]
    uv = (1 - a - b) * corners[:, 0] + a * corners[:, 1] + b * corners[:, 2]
    th, tw = mesh.texture.shape[:2]
    col = np.clip(np.floor(uv[:, 0] * tw), 0, tw - 1).astype(np.int64)
    row = np.clip(np.floor(uv[:, 1] * th), 0, th - 1).astype(np.int64)
    return mesh.texture[row, col]


def kinect_depth_noise(depth: np.ndarray, rng: np.random.Generator, *, baseline: float = 0.075,
                       focal: float = 580.0, disparity_step: float = 1 / 8,
                       sigma: float = 0.08, edge_dropout: bool = True,
                       edge_jump: float = 0.02, valid_range: tuple[float, float] = (0.4, 8.0),
                       ) -> np.ndarray:
    """``depth`` as a structured-light sensor would see it.

    The sensor measures disparity ``d = focal·baseline/z`` (pixels): Gaussian noise of
    ``sigma`` px is added in disparity and the result rounded to ``disparity_step`` (the
    Kinect's 1/8 px sub-pixel step), so the axial error grows as z²·sigma/(focal·baseline).
    With ``edge_dropout`` pixels next to a depth jump larger than ``edge_jump``·z (and, at
    random, half of their neighbours) become NaN, as do depths outside ``valid_range``.
    """
    z = np.asarray(depth, np.float64)
    if z.ndim != 2:
        raise ValidationError(f"kinect_depth_noise: depth must be (H, W), got {z.shape}")
    if not (baseline > 0 and focal > 0 and disparity_step > 0 and sigma >= 0):
        raise ValidationError("kinect_depth_noise: baseline, focal and disparity_step must "
                              "be positive and sigma non-negative")
    fb = focal * baseline
    with np.errstate(invalid="ignore", divide="ignore"):
        disparity = fb / z + rng.normal(0.0, sigma, z.shape)
        disparity = np.round(disparity / disparity_step) * disparity_step
        noisy = np.where(disparity > 0, fb / disparity, np.nan)
    noisy[~np.isfinite(z)] = np.nan
    noisy[(noisy < valid_range[0]) | (noisy > valid_range[1])] = np.nan
    if edge_dropout:
        noisy[_edge_mask(z, edge_jump, rng)] = np.nan
    return noisy.astype(np.float32)


def _edge_mask(z: np.ndarray, jump: float, rng: np.random.Generator) -> np.ndarray:
    """Pixels beside a depth discontinuity (or beside a hole), plus a random half of the
    pixels around those."""
    filled = np.where(np.isfinite(z), z, np.inf)
    edge = np.zeros(z.shape, bool)
    for axis in (0, 1):
        a = np.take(filled, np.arange(z.shape[axis] - 1), axis=axis)
        b = np.take(filled, np.arange(1, z.shape[axis]), axis=axis)
        with np.errstate(invalid="ignore"):
            step = np.abs(a - b) > jump * np.minimum(a, b)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis] = slice(0, -1)
        hi[axis] = slice(1, None)
        edge[tuple(lo)] |= step
        edge[tuple(hi)] |= step
    edge &= np.isfinite(z)
    grown = edge.copy()
    grown[1:] |= edge[:-1]
    grown[:-1] |= edge[1:]
    grown[:, 1:] |= edge[:, :-1]
    grown[:, :-1] |= edge[:, 1:]
    return edge | (grown & (rng.random(z.shape) < 0.5))


def backproject(depth: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """The organized (H, W, 3) float32 points of ``depth`` in the camera frame."""
    z = np.asarray(depth, np.float64)
    if z.shape != (intrinsics.height, intrinsics.width):
        raise ValidationError(f"backproject: depth is {z.shape[::-1]} (W×H) but the "
                              f"intrinsics are {intrinsics.width}×{intrinsics.height}")
    u, v = np.meshgrid(np.arange(intrinsics.width), np.arange(intrinsics.height))
    x = (u - intrinsics.cx) / intrinsics.fx * z
    y = (v - intrinsics.cy) / intrinsics.fy * z
    return np.stack([x, y, z], -1).astype(np.float32)


def project(points: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Pixel coordinates (…, 2) as (u, v) of camera-frame ``points`` (…, 3)."""
    p = np.asarray(points, np.float64)
    return np.stack([intrinsics.fx * p[..., 0] / p[..., 2] + intrinsics.cx,
                     intrinsics.fy * p[..., 1] / p[..., 2] + intrinsics.cy], -1)


def look_at(eye: Any, target: Any, up: Any = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``world_from_camera`` of a camera at ``eye`` looking at ``target``, with the image's
    up (-y) as close to ``up`` as possible."""
    eye_v = np.asarray(eye, np.float64)
    forward = np.asarray(target, np.float64) - eye_v
    if not np.linalg.norm(forward) > 0:
        raise ValidationError("look_at: eye and target coincide")
    z = forward / np.linalg.norm(forward)
    x = np.cross(z, np.asarray(up, np.float64))
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else
                     np.array([1.0, 0.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye_v
    return pose
