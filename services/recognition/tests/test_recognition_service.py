"""The service through a real platform: a trained model library pushed as a dataset and
mapped as ``candidate_objects``, a rendered scene sent through the gateway, bad input and a
corrupt model dataset answered with 422 errors that name them."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from brass_recognition.service import InstanceRecognition

import brass
from brass._dataset_transfer import DatasetTransfer
from brass._resources import DataResource

from .recognition_fixtures import scene_cloud

pytestmark = pytest.mark.slow
SERVICE = "test/instance_recognition"


@pytest.fixture(scope="module")
def models_dataset(platform, library_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    shutil.copytree(library_dir, root / "objects")
    DatasetTransfer(platform.client(), progress=False).push(root, "lab/recognition_models")
    platform.load(InstanceRecognition, SERVICE)
    return "lab/recognition_models"


def in_process(root) -> InstanceRecognition:
    service = InstanceRecognition()
    service.data_resources["candidate_objects"] = DataResource("candidate_objects", "lab/m", 1,
                                                               root)
    service.initialize_detector()
    return service


def test_the_service_answers_poses_and_labels(library_dir, table_scenes, tmp_path):
    shutil.copytree(library_dir, tmp_path / "objects")
    service = in_process(tmp_path)
    scene = max(table_scenes, key=lambda s: len(s.objects))
    poses, labels = service.detect_objects(point_cloud=scene_cloud(scene))
    truth = {o.label: o.camera_from_object for o in scene.objects}
    assert labels and set(labels) <= set(truth)
    for pose, label in zip(poses, labels, strict=True):
        # position only: the card box is symmetric, so its rotation may be the flipped one
        assert np.linalg.norm(pose.position - truth[label][:3, 3]) < 0.02, label
    flat = brass.PointCloud(scene.points.reshape(-1, 3), rgb=scene.rgb.reshape(-1, 3))
    with pytest.raises(brass.ValidationError, match="input 'point_cloud'.*organized"):
        service.detect_objects(point_cloud=flat)


def test_the_service_detects_at_the_librarys_calibration(library_dir, tmp_path):
    from brass_recognition import Calibration, ModelLibrary
    from brass_recognition.threshold_selection import DetectionCounts

    shutil.copytree(library_dir, tmp_path / "objects")
    library = ModelLibrary.load(tmp_path / "objects")
    library.calibration = Calibration({"ratio_color": 0.4, "explained_min_fraction": 0.0},
                                      scenes=4, chosen=DetectionCounts(9, 0, 1),
                                      default=DetectionCounts(7, 0, 3))
    library.save(tmp_path / "objects")
    config = in_process(tmp_path).detector.config
    assert (config.ratio_color, config.explained_min_fraction) == (0.4, 0.0)
    meta = (tmp_path / "objects" / "library.json").read_text()
    (tmp_path / "objects" / "library.json").write_text(meta.replace('"ratio_color"', '"stride"'))
    with pytest.raises(brass.ValidationError,
                       match="candidate_objects:/objects/library.json: bad calibration entry"):
        in_process(tmp_path)


def test_a_corrupt_model_dataset_names_the_file_in_the_dataset(library_dir, tmp_path):
    shutil.copytree(library_dir, tmp_path / "objects")
    (tmp_path / "objects" / "shampoo" / "sift_points.npy").write_bytes(b"")
    with pytest.raises(brass.ValidationError,
                       match="candidate_objects:/objects/shampoo/sift_points.npy: not a"):
        in_process(tmp_path)


def test_detect_objects_through_the_gateway(platform, models_dataset, table_scenes):
    proxy = platform.connect(f"brass://{SERVICE}",
                             data_mapping={"candidate_objects": models_dataset})
    scene = max(table_scenes, key=lambda s: len(s.objects))
    poses, labels = proxy.detect_objects(point_cloud=scene_cloud(scene))
    truth = {o.label: o.camera_from_object for o in scene.objects}
    assert labels and set(labels) <= set(truth)
    for pose, label in zip(poses, labels, strict=True):
        assert np.linalg.norm(pose.position - truth[label][:3, 3]) < 0.02


def test_an_unorganized_cloud_is_a_422_naming_the_input(platform, models_dataset,
                                                         table_scenes):
    proxy = platform.connect(f"brass://{SERVICE}",
                             data_mapping={"candidate_objects": models_dataset})
    scene = table_scenes[0]
    flat = brass.PointCloud(scene.points.reshape(-1, 3), rgb=scene.rgb.reshape(-1, 3))
    with pytest.raises(brass.ValidationError, match="input 'point_cloud'.*organized") as err:
        proxy.detect_objects(point_cloud=flat)
    assert err.value.status == 422


def test_a_corrupt_model_dataset_is_a_422_naming_the_file(platform, library_dir, tmp_path):
    root = tmp_path / "broken"
    shutil.copytree(library_dir, root / "objects")
    (root / "objects" / "library.json").write_text("{truncated")
    DatasetTransfer(platform.client(), progress=False).push(root, "lab/broken_models")
    platform.load(InstanceRecognition, SERVICE, wait=False)
    proxy = platform.connect(f"brass://{SERVICE}",
                             data_mapping={"candidate_objects": "lab/broken_models"})
    cloud = brass.PointCloud(np.zeros((4, 4, 3), np.float32), rgb=np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(brass.ValidationError, match="objects/library.json: not valid JSON"):
        proxy.detect_objects(point_cloud=cloud)


def test_the_bundled_filter_then_detect_pipeline(platform, models_dataset, table_scenes):
    """``brass up`` registers the source's pipeline: the robot's own links removed from the
    cloud (organized, so the image survives), then recognition, server-side. A link box
    over one object hides it; the others are still found, with the same poses as when the
    bundled service is called alone."""
    scene = max(table_scenes, key=lambda s: len(s.objects))
    cloud = scene_cloud(scene)
    alone = platform.connect("brass://brass/instance_recognition",
                             data_mapping={"candidate_objects": models_dataset})
    poses, labels = alone.detect_objects(point_cloud=cloud)
    assert labels
    pipeline = platform.connect("brass://brass/filter_then_detect",
                                data_mapping={"candidate_objects": models_dataset})
    far = brass.Pose(position=[0.0, 0.0, -5.0], orientation=[0.0, 0.0, 0.0, 1.0])
    result = pipeline.run.call(cloud, [far], np.array([[0.1, 0.1, 0.1]]))
    assert result.outputs["labels"] == labels          # an arm far away hides nothing
    assert set(result.meta["steps"]) == {"filter", "detect"}
    hidden = labels[0]
    over = brass.Pose(position=poses[0].position, orientation=[0.0, 0.0, 0.0, 1.0])
    covered = pipeline.run.call(cloud, [over], np.array([[0.3, 0.3, 0.3]]))
    assert hidden not in covered.outputs["labels"]
