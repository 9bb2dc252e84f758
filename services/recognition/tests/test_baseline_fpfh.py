"""The FPFH + RANSAC + ICP baseline: it finds distinct shapes on a table, reports nothing on
an empty table, and refuses clouds it cannot read."""

from __future__ import annotations

import numpy as np
import pytest
from brass_recognition.baseline_fpfh import BaselineInputError, FpfhBaseline, model_cloud
from brass_recognition.scenes import TrainingView, render_training_views
from brass_recognition.scenes_dataset import SplitConfig, generate_scene, scene_cloud, scene_truth
from brass_recognition.scenes_objects import OBJECTS_ROOT

from brass import CameraIntrinsics, PointCloud
from brass_datasets.recognition_metrics import score_scene
from brass_datasets.render import Intrinsics, Scene, TexturedMesh, backproject, look_at

needs_scans = pytest.mark.skipif(not (OBJECTS_ROOT / "soap").is_dir(),
                                 reason="shared object scans not present")
K = Intrinsics.kinect(320, 240)


def cloud_of(scene: Scene, camera: np.ndarray, gravity: np.ndarray | None) -> PointCloud:
    out = scene.render(K, camera)
    return PointCloud(xyz=backproject(out.depth, K), rgb=out.rgb,
                      intrinsics=CameraIntrinsics(width=K.width, height=K.height, fx=K.fx,
                                                  fy=K.fy, cx=K.cx, cy=K.cy),
                      gravity=gravity)


def step_block() -> TexturedMesh:
    """Two boxes making a step: an object without a symmetry."""
    low, high = TexturedMesh.box([0.12, 0.08, 0.04]), TexturedMesh.box([0.05, 0.08, 0.04])
    vertices = np.vstack([low.vertices, high.vertices + [0.035, 0.0, 0.04]]) - [0, 0, 0.01]
    triangles = np.vstack([low.triangles, high.triangles + len(low.vertices)])
    return TexturedMesh(vertices, triangles)


@pytest.fixture(scope="module")
def block_baseline() -> FpfhBaseline:
    box = step_block()
    views = []
    for i in range(8):
        scene = Scene()
        yaw = 2 * np.pi * i / 8
        pose = np.eye(4)
        pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        pose[2, 3] = 0.03
        scene.add(box, pose)
        camera = look_at([0.5, 0, 0.3], [0, 0, 0.03])
        out = scene.render(K, camera)
        views.append(TrainingView(out.rgb, backproject(out.depth, K), K,
                                  np.linalg.inv(camera) @ pose, out.instance == 0))
    return FpfhBaseline({"box": model_cloud("box", views)})


def table_scene() -> tuple[Scene, np.ndarray, np.ndarray]:
    scene = Scene()
    scene.add(TexturedMesh.plane(1.5, 1.5), np.eye(4))
    camera = look_at([0, -0.7, 0.5], [0, 0, 0])
    gravity = np.linalg.inv(camera)[:3, :3] @ [0, 0, -1]
    return scene, camera, gravity


def test_an_empty_table_gives_no_detections(block_baseline: FpfhBaseline) -> None:
    scene, camera, gravity = table_scene()
    assert block_baseline.detect(cloud_of(scene, camera, gravity)) == []


@pytest.mark.slow
def test_a_block_on_the_table_is_found_at_its_pose(block_baseline: FpfhBaseline) -> None:
    scene, camera, gravity = table_scene()
    pose = np.eye(4)
    pose[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    pose[:3, 3] = (0.05, 0.02, 0.03)
    scene.add(step_block(), pose)
    found = block_baseline.detect(cloud_of(scene, camera, gravity))
    assert [d.label for d in found] == ["box"]
    true = np.linalg.inv(camera) @ pose
    corners = step_block().vertices
    at_true = corners @ true[:3, :3].T + true[:3, 3]
    at_found = corners @ found[0].pose[:3, :3].T + found[0].pose[:3, 3]
    assert np.linalg.norm(at_true - at_found, axis=1).max() < 0.01


def test_bad_clouds_are_refused_with_the_input_named(block_baseline: FpfhBaseline) -> None:
    baseline = block_baseline
    with pytest.raises(BaselineInputError, match="expected PointCloud"):
        baseline.detect(np.zeros((4, 4, 3)))  # type: ignore[arg-type]
    with pytest.raises(BaselineInputError, match="organized"):
        baseline.detect(PointCloud(xyz=np.zeros((500, 3), np.float32)))
    with pytest.raises(BaselineInputError, match="only 0 points have depth"):
        baseline.detect(PointCloud(xyz=np.full((10, 10, 3), np.nan, np.float32)))
    wall = Scene()
    wall.add(TexturedMesh.plane(2, 2), look_at([0, 0, 0], [0, 1, 0]))
    camera = look_at([0, -0.8, 0.1], [0, 0, 0.1])
    down = np.linalg.inv(camera)[:3, :3] @ [0, 0, -1]
    with pytest.raises(BaselineInputError, match="no table plane"):
        baseline.detect(cloud_of(wall, camera, down))
    with pytest.raises(BaselineInputError, match="at least one library model"):
        FpfhBaseline({})


@needs_scans
@pytest.mark.slow
def test_baseline_on_a_generated_scene() -> None:
    labels = ("soap", "book_holder_2")
    views = {label: render_training_views(OBJECTS_ROOT / label, n_views=12, intrinsics=K)
             for label in labels}
    baseline = FpfhBaseline.from_training_views(views)
    config = SplitConfig(split="challenge", scenes=1, labels=labels, width=320,
                         min_objects=2, max_objects=2)
    scene = generate_scene(config, 0)
    found = baseline.detect(scene_cloud(scene))
    score = score_scene([d.label for d in found], [d.pose for d in found],
                        scene_truth(config, 0, scene))
    assert score.true_positives == 2 and score.false_positives == 0
    assert score.pose_correct == 2
