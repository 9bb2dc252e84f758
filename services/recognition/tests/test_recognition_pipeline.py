"""Training and detection end to end on rendered real scans: the trained mesh matches the
scan, the library round-trips through its on-disk format, and detection finds the objects
of rendered table scenes with correct labels and poses and declares nothing else."""

from __future__ import annotations

import numpy as np
import pytest
from brass_recognition.config import DetectionConfig
from brass_recognition.model import ModelLibrary
from brass_recognition.recognizer import Recognizer, scene_arrays
from brass_recognition.scenes_layout import compose_scene
from brass_recognition.scenes_objects import load_scan
from scipy.spatial import cKDTree

import brass
from brass_datasets.recognition_metrics import add_s
from brass_datasets.render import Scene, TexturedMesh, backproject, look_at

from .recognition_fixtures import LABELS, scene_cloud

pytestmark = pytest.mark.slow


def test_the_trained_mesh_and_features_lie_on_the_scan(library_dir):
    library = ModelLibrary.load(library_dir)
    assert library.labels == sorted(LABELS)
    for obj in library.objects:
        scan = cKDTree(load_scan(obj.label).mesh.vertices)
        mesh_error, _ = scan.query(obj.mesh_vertices)
        assert np.median(mesh_error) < 0.003, obj.label
        for name in ("sift", "color", "shape"):
            model = obj.features[name]
            assert len(model) > 100, (obj.label, name)
            error, _ = scan.query(model.points)
            assert np.median(error) < 0.004, (obj.label, name)


def test_detection_finds_the_objects_with_their_poses(library_dir, table_scenes):
    recognizer = Recognizer(ModelLibrary.load(library_dir),
                            config=DetectionConfig(blending=False))
    correct = present = declared = 0
    for scene in table_scenes:
        truth = {o.label: o for o in scene.objects}
        present += len(truth)
        detections = recognizer.detect(scene_cloud(scene))
        declared += len(detections)
        for d in detections:
            assert d.label in truth, f"declared {d.label} in a scene of {sorted(truth)}"
            expected = truth[d.label]
            assert add_s(d.pose, expected.camera_from_object, expected.model_points) < (
                0.1 * expected.diameter), d.label
            correct += 1
        assert len({d.label for d in detections}) == len(detections)
    assert declared == correct
    assert correct >= 0.6 * present, f"found {correct} of {present}"


def test_an_object_outside_the_library_is_not_declared(library_dir):
    recognizer = Recognizer(ModelLibrary.load(library_dir),
                            config=DetectionConfig(blending=False))
    rng = np.random.default_rng(11)
    scene = compose_scene([load_scan("soap"), load_scan("blue_cup")], [True, True], rng,
                          width=320)
    assert recognizer.detect(scene_cloud(scene)) == []


def test_a_table_without_objects_gives_no_detections(library_dir, table_scenes):
    recognizer = Recognizer(ModelLibrary.load(library_dir),
                            config=DetectionConfig(blending=False))
    k = table_scenes[0].intrinsics
    world = Scene()
    world.add(TexturedMesh.plane(1.2, 1.2, TexturedMesh.chessboard()), np.eye(4))
    camera = look_at([0.0, -0.6, 0.5], [0.0, 0.0, 0.0])
    render = world.render(k, camera)
    gravity = np.linalg.inv(camera)[:3, :3] @ np.array([0.0, 0.0, -1.0])
    cloud = brass.PointCloud(backproject(render.depth, k), rgb=render.rgb, gravity=gravity,
                             intrinsics=brass.CameraIntrinsics(width=k.width, height=k.height,
                                                               fx=k.fx, fy=k.fy, cx=k.cx,
                                                               cy=k.cy))
    assert recognizer.detect(cloud) == []


def _yaw(angle: float, x: float) -> np.ndarray:
    pose = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[0, 3] = x
    return pose


def test_touching_objects_are_recovered_from_one_cluster(library_dir, table_scenes):
    """Two objects pressed together form one cluster; the first pass declares one of them,
    and removing its points and re-segmenting finds the other (Section 2.2.4.4)."""
    shampoo, poker = load_scan("shampoo"), load_scan("poker_1")
    world = Scene()
    world.add(TexturedMesh.plane(1.2, 1.2, TexturedMesh.chessboard()), np.eye(4))
    world.add(shampoo.mesh, _yaw(0.3, 0.0) @ shampoo.table_from_object)
    gap = shampoo.footprint_radius + poker.footprint_radius - 0.035
    world.add(poker.mesh, _yaw(1.2, gap) @ poker.table_from_object)
    k = table_scenes[0].intrinsics
    camera = look_at([0.05, -0.45, 0.45], [0.05, 0.0, 0.03])
    render = world.render(k, camera)
    cloud = brass.PointCloud(
        backproject(render.depth, k), rgb=render.rgb,
        gravity=np.linalg.inv(camera)[:3, :3] @ np.array([0.0, 0.0, -1.0]),
        intrinsics=brass.CameraIntrinsics(width=k.width, height=k.height, fx=k.fx, fy=k.fy,
                                          cx=k.cx, cy=k.cy))
    library = ModelLibrary.load(library_dir)
    once = Recognizer(library, config=DetectionConfig(blending=False, undersegmentation=False))
    twice = Recognizer(library, config=DetectionConfig(blending=False))
    assert len(once.detect(cloud)) == 1
    assert sorted(d.label for d in twice.detect(cloud)) == ["poker_1", "shampoo"]


def _found(recognizer: Recognizer, scenes: list) -> int:
    found = 0
    for scene in scenes:
        truth = {o.label for o in scene.objects}
        found += len({d.label for d in recognizer.detect(scene_cloud(scene))} & truth)
    return found


def test_dense_models_and_queries_find_more_than_sparse_keypoints(library_dir, table_scenes):
    """The trend of the source's Table 2.6: dense features recall more objects."""
    library = ModelLibrary.load(library_dir)
    dense = Recognizer(library, config=DetectionConfig(blending=False))
    sparse = Recognizer(library, config=DetectionConfig(blending=False, keypoint_models=True,
                                                        keypoint_queries=True))
    assert _found(dense, table_scenes) > _found(sparse, table_scenes)


@pytest.mark.parametrize("intensity, ambient", [(0.45, 0.2), (1.3, 0.5)])
def test_the_colour_check_holds_in_a_much_dimmer_or_brighter_light(library_dir, monkeypatch,
                                                                   intensity, ambient):
    # the training light is ambient 0.4 + diffuse 0.6 at intensity 1; plain L*a*b* moved a*
    # and b* with the light so far that the true pose failed s^color / |F^color| > r_color
    from brass_recognition import scenes_layout

    from brass_datasets.render import Lighting

    monkeypatch.setattr(scenes_layout, "random_lighting", lambda rng: Lighting(
        (0.3, -0.2, -1.0), ambient=ambient, diffuse=1.0 - ambient, intensity=intensity))
    library = ModelLibrary.load(library_dir)
    recognizer = Recognizer(library, config=DetectionConfig(blending=False))
    scene = compose_scene([load_scan("shampoo")], [False], np.random.default_rng(5), width=640)
    truth = scene.objects[0]
    cloud = scene_arrays(scene_cloud(scene))
    table, masks = recognizer.segment(cloud)
    assert len(masks) == 1
    scores = recognizer.score_cluster(cloud.rgb, cloud.xyz, masks[0], cloud.camera,
                                      table=table.plane)
    row = int(np.flatnonzero(scores.evidence.objects == library.labels.index("shampoo"))[0])
    assert add_s(scores.poses[row], truth.camera_from_object, truth.model_points) < (
        0.1 * truth.diameter)
    colour_share = scores.evidence.raw[row, 2] / scores.evidence.query_counts[1]
    assert colour_share > DetectionConfig().ratio_color, colour_share
