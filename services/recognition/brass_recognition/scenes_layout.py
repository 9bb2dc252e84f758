"""One test scene of the recognition benchmark: objects resting on a table, a camera, light
and a Kinect-like sensor, with the ground truth.

How a scene differs from the training renders (the source's test data differed the same
ways: other rooms, other days, a hand-held or robot-mounted Kinect):

- objects rest on their training face at a random yaw and position, packed close enough to
  occlude one another, never interpenetrating (their footprint circles do not overlap);
- camera height 0.2-0.6 m above the table and 0.55-1.0 m away, a random azimuth within 50°
  of the table's front; focal length 500-600 px (training: 525) and the principal point off
  centre by up to 8 px (at 640×480);
- a random directional light and ambient level, a random table top and back wall;
- depth from ``kinect_depth_noise`` (noise and quantisation in disparity, holes at edges)
  and colour with sensor noise and a slight blur.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from brass_datasets.render import (
    Intrinsics,
    Lighting,
    Scene,
    TexturedMesh,
    backproject,
    kinect_depth_noise,
    look_at,
)

from .scenes_imposters import table_texture, wall_texture
from .scenes_objects import SceneObject

TABLE_ID = 1000
WALL_ID = 1001
GAP = 0.005                 # metres between footprint circles


@dataclass(frozen=True)
class TruthObject:
    label: str
    camera_from_object: np.ndarray      # 4×4
    visible_fraction: float             # visible pixels / pixels if nothing occluded it
    imposter: bool
    diameter: float
    model_points: np.ndarray            # (K, 3) object frame


@dataclass(frozen=True)
class TestScene:
    rgb: np.ndarray                     # (H, W, 3) uint8
    points: np.ndarray                  # (H, W, 3) float32 camera frame, NaN = no depth
    intrinsics: Intrinsics
    gravity: np.ndarray                 # (3,) unit, camera frame
    world_from_camera: np.ndarray
    objects: list[TruthObject]
    instance: np.ndarray                # (H, W) int32: index into objects, -1 elsewhere


def _yaw_at(angle: float, x: float, y: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:2, 3] = (x, y)
    return pose


def place_on_table(objects: list[SceneObject], rng: np.random.Generator,
                   ) -> list[np.ndarray]:
    """``world_from_object`` of each object on the table z = 0, footprints apart."""
    half = 0.03 + 0.05 * np.sqrt(len(objects))     # tight: objects hide one another
    for _ in range(50):
        centres: list[tuple[float, float, float]] = []
        for obj in objects:
            r = obj.footprint_radius
            for _ in range(300):
                x, y = rng.uniform(-half, half, 2)
                if all(np.hypot(x - cx, y - cy) >= r + cr + GAP for cx, cy, cr in centres):
                    centres.append((x, y, r))
                    break
            else:
                break
        if len(centres) == len(objects):
            return [_yaw_at(rng.uniform(0, 2 * np.pi), x, y) @ obj.table_from_object
                    for (x, y, _), obj in zip(centres, objects, strict=True)]
        half *= 1.1
    raise RuntimeError(f"could not place {len(objects)} objects without overlap")


def random_intrinsics(rng: np.random.Generator, width: int) -> Intrinsics:
    scale = width / 640
    focal = rng.uniform(500, 600) * scale
    cx, cy = (np.array([319.5, 239.5]) + rng.uniform(-8, 8, 2)) * scale
    return Intrinsics(focal, focal, float(cx), float(cy), width, round(width * 3 / 4))


def random_camera(rng: np.random.Generator, centre: np.ndarray) -> np.ndarray:
    azimuth = -np.pi / 2 + rng.uniform(-np.radians(50), np.radians(50))
    distance, height = rng.uniform(0.55, 1.0), rng.uniform(0.2, 0.6)
    eye = centre + [distance * np.cos(azimuth), distance * np.sin(azimuth), height]
    target = centre + np.r_[rng.uniform(-0.03, 0.03, 2), 0.03]
    return look_at(eye, target)


def random_lighting(rng: np.random.Generator) -> Lighting:
    ambient = rng.uniform(0.2, 0.5)
    direction = np.r_[rng.uniform(-1, 1, 2), -rng.uniform(0.5, 2.0)]
    return Lighting(direction, ambient, 1.0 - ambient, rng.uniform(0.7, 1.3))


def _surroundings(scene: Scene, rng: np.random.Generator) -> None:
    scene.add(TexturedMesh.plane(rng.uniform(1.4, 2.0), rng.uniform(1.2, 1.6),
                                 table_texture(rng)), np.eye(4), TABLE_ID)
    wall = np.eye(4)
    wall[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]     # facing -y, the cameras' side
    wall[:3, 3] = (0, rng.uniform(0.8, 1.5), 0.5)
    scene.add(TexturedMesh.plane(4.0, 1.0, wall_texture(rng)), wall, WALL_ID)


def _footprints(objects: list[SceneObject], poses: list[np.ndarray], k: Intrinsics,
                world_from_camera: np.ndarray) -> list[int] | None:
    """Pixels of each object unoccluded, or None if one leaves the image."""
    counts = []
    for obj, pose in zip(objects, poses, strict=True):
        alone = Scene()
        alone.add(obj.mesh, pose, 0)
        mask = alone.render(k, world_from_camera).instance == 0
        if not mask.any() or mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[
                :, -1].any():
            return None
        counts.append(int(mask.sum()))
    return counts


def _sensor_colour(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    blurred = cv2.GaussianBlur(rgb, (3, 3), rng.uniform(0.3, 0.9))
    noisy = blurred.astype(np.float32) + rng.normal(0, rng.uniform(1.5, 4.0), rgb.shape)
    return np.asarray(noisy.clip(0, 255).astype(np.uint8))


def compose_scene(objects: list[SceneObject], imposter: list[bool], rng: np.random.Generator,
                  width: int = 640) -> TestScene:
    """Render ``objects`` on a table; ``imposter[i]`` marks those not in the library."""
    for _ in range(20):
        poses = place_on_table(objects, rng)
        centre = np.r_[np.mean([p[:2, 3] for p in poses], axis=0), 0.0]
        k = random_intrinsics(rng, width)
        for _ in range(10):
            world_from_camera = random_camera(rng, centre)
            unoccluded = _footprints(objects, poses, k, world_from_camera)
            if unoccluded is not None:
                return _render(objects, imposter, poses, k, world_from_camera, unoccluded, rng)
    raise RuntimeError(f"no camera sees all {len(objects)} objects whole")


def _render(objects: list[SceneObject], imposter: list[bool], poses: list[np.ndarray],
            k: Intrinsics, world_from_camera: np.ndarray, unoccluded: list[int],
            rng: np.random.Generator) -> TestScene:
    scene = Scene()
    for i, (obj, pose) in enumerate(zip(objects, poses, strict=True)):
        scene.add(obj.mesh, pose, i)
    _surroundings(scene, rng)
    out = scene.render(k, world_from_camera, random_lighting(rng))
    depth = kinect_depth_noise(out.depth, rng, focal=k.fx)
    camera_from_world = np.linalg.inv(world_from_camera)
    truth = [TruthObject(obj.label, camera_from_world @ pose,
                         float((out.instance == i).sum()) / unoccluded[i], imposter[i],
                         obj.diameter, obj.model_points)
             for i, (obj, pose) in enumerate(zip(objects, poses, strict=True))]
    gravity = camera_from_world[:3, :3] @ np.array([0.0, 0.0, -1.0])
    instance = np.where(out.instance < len(objects), out.instance, -1).astype(np.int32)
    return TestScene(_sensor_colour(out.rgb, rng), backproject(depth, k), k, gravity,
                     world_from_camera, truth, instance)
