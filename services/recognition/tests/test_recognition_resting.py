"""Resting poses (brass_recognition.resting): the turntable recorded at training, and the
turn-and-slide search that stands an object on the scene's table where its points are."""

from __future__ import annotations

import numpy as np
import pytest
from brass_recognition.geometry import Plane, transform, voxel_count
from brass_recognition.model import FeatureModel, ModelLibrary, ObjectModel
from brass_recognition.resting import MODEL_CELL_M, RestingModel, resting_poses
from scipy.spatial import cKDTree


def _box_surface(size: tuple[float, float, float], step: float = 0.004
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Points on a box standing on z = 0 (its bottom left out) and their outward normals."""
    sx, sy, sz = size
    points, normals = [], []
    u = np.arange(-0.5, 0.5 + 1e-9, step / max(size))
    for axis, extent in ((0, sx), (1, sy), (2, sz)):
        others = [a for a in range(3) if a != axis]
        a, b = np.meshgrid(u * size[others[0]], u * size[others[1]])
        for sign in (-1.0, 1.0):
            if axis == 2 and sign < 0:
                continue
            face = np.zeros((a.size, 3))
            face[:, others[0]], face[:, others[1]] = a.ravel(), b.ravel()
            face[:, axis] = sign * extent / 2
            normal = np.zeros(3)
            normal[axis] = sign
            points.append(face)
            normals.append(np.tile(normal, (len(face), 1)))
    cloud = np.concatenate(points) + [0.0, 0.0, sz / 2]
    return cloud, np.concatenate(normals)


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """camera_from_world of a camera at ``eye`` looking at ``target`` (z forward)."""
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    rotation = np.stack([x, np.cross(z, x), z])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = rotation, -rotation @ eye
    return pose


def _add_s(estimate: np.ndarray, truth: np.ndarray, points: np.ndarray) -> float:
    """Mean distance from the true placement of ``points`` to the nearest estimated one."""
    return float(cKDTree(transform(estimate, points)).query(transform(truth, points))[0].mean())


def _uniform_box(step: float = 0.004) -> tuple[ObjectModel, np.ndarray, np.ndarray]:
    points, normals = _box_surface((0.09, 0.04, 0.12), step)
    colour = FeatureModel(points.astype(np.float32),
                          np.tile([60.0, -40.0, 30.0], (len(points), 1)).astype(np.float32))
    model = ObjectModel("box", np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32),
                        points.astype(np.float32), {"color": colour}, 100, 0.16,
                        {"support_plane": [0.0, 0.0, 1.0, 0.0]})
    return model, points, normals


@pytest.mark.parametrize(("yaw_deg", "step"), [(0.0, 0.004), (70.0, 0.004), (200.0, 0.004),
                                               (70.0, 0.0005)])
def test_an_untextured_box_on_the_table_is_stood_where_its_visible_faces_are(yaw_deg, step):
    model, points, normals = _uniform_box(step)
    camera_from_world = _look_at(np.array([0.1, -0.6, 0.45]), np.array([0.0, 0.0, 0.05]))
    world_from_object = np.eye(4)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    world_from_object[:2, :2] = [[c, -s], [s, c]]
    world_from_object[:3, 3] = [0.04, -0.02, 0.0]
    truth = camera_from_world @ world_from_object
    eye = np.linalg.inv(camera_from_world)[:3, 3]
    placed = transform(world_from_object, points)
    facing = ((normals @ world_from_object[:3, :3].T) * (eye - placed)).sum(axis=1) > 0
    rng = np.random.default_rng(1)
    seen = transform(camera_from_world, placed[facing]) + rng.normal(0, 0.001, (facing.sum(), 3))
    up = camera_from_world[:3, :3] @ [0.0, 0.0, 1.0]
    table = Plane(up, float(-up @ camera_from_world[:3, 3]), 0)  # world z = 0

    found = resting_poses(RestingModel.of(model), table, seen)  # type: ignore[arg-type]

    assert found, "no resting pose"
    best, inliers = found[0]
    assert inliers > 0.8 * min(len(seen), 200)
    assert _add_s(best, truth, points) < 0.005  # the box's half-turn symmetry allowed
    assert abs(best[:3, :3] @ [0.0, 0.0, 1.0] @ up - 1.0) < 1e-6  # upright on the table


def test_the_search_runs_on_the_model_thinned_to_one_point_per_cell():
    model, points, _ = _uniform_box(0.0005)  # 0.5 mm apart: about 16 points per 2 mm cell
    resting = RestingModel.of(model)
    assert resting is not None
    assert voxel_count(resting.points, MODEL_CELL_M) == len(resting.points) < len(points) / 8
    # the kept points (each cell's centroid) lie on the box's faces
    near, _ = cKDTree(transform(resting.rest_from_object, points)).query(resting.points)
    assert near.max() < 0.5 * np.sqrt(3) * MODEL_CELL_M


def test_without_a_support_plane_there_are_no_resting_poses():
    model, _, _ = _uniform_box()
    model.metadata.pop("support_plane")
    assert RestingModel.of(model) is None


def test_training_records_the_turntable_the_object_stood_on(library_dir):
    from brass_recognition.scenes_objects import load_scan

    library = ModelLibrary.load(library_dir)
    for obj in library.objects:
        plane = np.asarray(obj.metadata["support_plane"])
        table_from_object = load_scan(obj.label).table_from_object
        up = table_from_object[:3, :3].T @ [0.0, 0.0, 1.0]  # the table's normal, object frame
        assert np.degrees(np.arccos(np.clip(plane[:3] @ up, -1, 1))) < 3.0, obj.label
        lowest = float((obj.cloud.astype(np.float64) @ plane[:3]).min() + plane[3])
        assert 0.0 <= lowest < 0.012, obj.label  # the cloud stands just above it


def test_without_any_sift_correspondence_an_object_is_posed_by_colour_and_shape(
        library_dir, table_scenes):
    """SIFT matching switched off (no correspondence is close enough): the objects a cluster
    shows are still candidates by colour, and their resting poses put them where they are."""
    from brass_recognition import DetectionConfig, Recognizer
    from brass_recognition.segmentation import cluster_pixels, find_table, object_pixels
    from brass_recognition.views import Camera

    from .recognition_fixtures import scene_cloud
    from .test_recognition_pipeline import add_s

    config = DetectionConfig(blending=False, max_match_distance=0.0)
    recognizer = Recognizer(ModelLibrary.load(library_dir), config=config)
    labels = recognizer.library.labels
    posed = tried = 0
    for scene in table_scenes:
        cloud = scene_cloud(scene)
        camera = Camera.from_any(cloud.intrinsics)
        table = find_table(scene.points, scene.gravity, config, np.random.default_rng(0))
        masks = cluster_pixels(scene.points, object_pixels(scene.points, table, config),
                               config, 50)
        for index, truth in enumerate(scene.objects):
            seen = scene.instance == index
            if truth.visible_fraction < 0.8 or not masks:
                continue
            mask = max(masks, key=lambda m: int((m & seen).sum()))
            if (mask & seen).sum() < 0.8 * mask.sum():
                continue  # merged with a neighbour: not this test's case
            tried += 1
            scores = recognizer.score_cluster(scene.rgb, scene.points, mask, camera,
                                              table=table.plane)
            rows = [r for r, obj in enumerate(scores.evidence.objects)
                    if labels[int(obj)] == truth.label]
            assert rows, f"{truth.label} is no candidate by colour"
            assert scores.evidence.raw[rows[0], 0] == 0  # no RANSAC: only resting poses
            error = add_s(scores.poses[rows[0]], truth.camera_from_object, truth.model_points)
            posed += error < 0.1 * truth.diameter
    assert tried >= 4 and posed >= 0.75 * tried, f"{posed} of {tried} posed"
