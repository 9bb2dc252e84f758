"""Bad input and bad model datasets give errors that name what was wrong."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from brass_recognition import ModelLibraryError, RecognitionInputError
from brass_recognition.config import DetectionConfig, FeatureConfig
from brass_recognition.model import FeatureModel, ModelLibrary, ObjectModel
from brass_recognition.recognizer import Recognizer, scene_arrays

import brass

H, W = 48, 64
K = brass.CameraIntrinsics(width=W, height=H, fx=60.0, fy=60.0, cx=31.5, cy=23.5)


def tiny_library() -> ModelLibrary:
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.03, 0.03, (50, 3)).astype(np.float32)
    sift = rng.random((50, 128)).astype(np.float32)
    features = {"sift": FeatureModel(points, sift),
                "color": FeatureModel(points, rng.random((50, 3)).astype(np.float32)),
                "shape": FeatureModel(points, rng.random((50, 60)).astype(np.float32)),
                "keypoint": FeatureModel(points[:10], sift[:10])}
    obj = ObjectModel("cube", points, np.array([[0, 1, 2]], np.int32), points, features, 40,
                      0.1)
    return ModelLibrary([obj], FeatureConfig())


def table_cloud(height: float = 0.6) -> np.ndarray:
    """An organized view straight down onto a plane ``height`` metres away."""
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    z = np.full((H, W), height, np.float32)
    return np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=2)


def black_table_scene(height: float = 0.6) -> Any:
    """``table_cloud`` with a black image, as the recognizer's scene arrays."""
    return scene_arrays(brass.PointCloud(table_cloud(height), rgb=np.zeros((H, W, 3), np.uint8),
                                         intrinsics=K))


@pytest.fixture(scope="module")
def recognizer() -> Recognizer:
    return Recognizer(tiny_library(), config=DetectionConfig(blending=False))


def rgb() -> np.ndarray:
    return np.full((H, W, 3), 128, np.uint8)


def test_an_unorganized_cloud_is_refused(recognizer):
    cloud = brass.PointCloud(table_cloud().reshape(-1, 3), rgb=rgb().reshape(-1, 3))
    with pytest.raises(RecognitionInputError, match="input 'point_cloud'.*organized"):
        recognizer.detect(cloud)


def test_a_cloud_without_colour_is_refused(recognizer):
    with pytest.raises(RecognitionInputError, match="colour image"):
        recognizer.detect(brass.PointCloud(table_cloud(), intrinsics=K))


def test_image_and_cloud_sizes_must_match(recognizer):
    with pytest.raises(brass.ValidationError, match="same layout"):
        brass.PointCloud(table_cloud(), rgb=np.zeros((H, W - 1, 3), np.uint8))
    mismatched = SimpleNamespace(xyz=table_cloud(), rgb=np.zeros((H - 2, W, 3), np.uint8),
                                 intrinsics=K, gravity=None)
    with pytest.raises(RecognitionInputError, match="colour image is .*same size"):
        scene_arrays(mismatched)
    wrong_k = SimpleNamespace(xyz=table_cloud(), rgb=rgb(), gravity=None,
                              intrinsics=SimpleNamespace(fx=60, fy=60, cx=10, cy=10,
                                                         width=W * 2, height=H))
    with pytest.raises(RecognitionInputError, match="intrinsics are 128x48"):
        scene_arrays(wrong_k)


def test_intrinsics_are_required(recognizer):
    with pytest.raises(RecognitionInputError, match="intrinsics"):
        recognizer.detect(brass.PointCloud(table_cloud(), rgb=rgb()))


def test_all_nan_depth_is_refused(recognizer):
    xyz = np.full((H, W, 3), np.nan, np.float32)
    with pytest.raises(RecognitionInputError, match="every point is NaN"):
        recognizer.detect(brass.PointCloud(xyz, rgb=rgb(), intrinsics=K))


def test_no_table_plane_is_an_error(recognizer):
    rng = np.random.default_rng(1)
    xyz = table_cloud() + rng.normal(0, 0.2, (H, W, 3)).astype(np.float32)
    with pytest.raises(RecognitionInputError, match="no table plane"):
        recognizer.detect(brass.PointCloud(xyz, rgb=rgb(), intrinsics=K))


def test_a_plane_against_gravity_is_not_a_table(recognizer):
    # the plane faces the camera, but gravity says the camera looks along the table
    cloud = brass.PointCloud(table_cloud(), rgb=rgb(), intrinsics=K, gravity=[0.0, 1.0, 0.0])
    with pytest.raises(RecognitionInputError, match="no table plane"):
        recognizer.detect(cloud)


def test_an_empty_table_gives_no_detections(recognizer):
    cloud = brass.PointCloud(table_cloud(), rgb=rgb(), intrinsics=K, gravity=[0.0, 0.0, 1.0])
    assert recognizer.detect(cloud) == []


def test_the_library_round_trips(tmp_path):
    library = tiny_library()
    library.save(tmp_path / "objects")
    loaded = ModelLibrary.load(tmp_path / "objects")
    assert loaded.labels == ["cube"]
    for name, model in library.objects[0].features.items():
        np.testing.assert_array_equal(loaded.objects[0].features[name].descriptors,
                                      model.descriptors)


def test_an_empty_model_dataset_names_the_missing_file(tmp_path):
    (tmp_path / "objects").mkdir()
    with pytest.raises(ModelLibraryError, match="library.json: missing"):
        ModelLibrary.load(tmp_path / "objects")


def test_a_library_listing_no_objects_is_refused(tmp_path):
    tiny_library().save(tmp_path)
    meta = json.loads((tmp_path / "library.json").read_text())
    (tmp_path / "library.json").write_text(json.dumps({**meta, "objects": []}))
    with pytest.raises(ModelLibraryError, match="lists no objects"):
        ModelLibrary.load(tmp_path)


@pytest.mark.parametrize(("path", "content", "message"), [
    ("library.json", b"{not json", "library.json: not valid JSON"),
    ("cube/sift_descriptors.npy", b"\x93NUMPY garbage", "sift_descriptors.npy: not a readable"),
    ("cube/model.json", b"[]", "model.json: expected a JSON object"),
])
def test_a_corrupt_file_is_named(tmp_path, path, content, message):
    tiny_library().save(tmp_path)
    (tmp_path / path).write_bytes(content)
    with pytest.raises(ModelLibraryError, match=message):
        ModelLibrary.load(tmp_path)


def test_descriptors_of_the_wrong_shape_are_named(tmp_path):
    tiny_library().save(tmp_path)
    np.save(tmp_path / "cube" / "color_descriptors.npy", np.zeros((50, 4), np.float32))
    with pytest.raises(ModelLibraryError, match=r"color_descriptors.npy: expected float32 "
                                                r"\(N, 3\)"):
        ModelLibrary.load(tmp_path)


def test_a_missing_array_is_named(tmp_path):
    tiny_library().save(tmp_path)
    Path(tmp_path / "cube" / "mesh_vertices.npy").unlink()
    with pytest.raises(ModelLibraryError, match="mesh_vertices.npy: missing"):
        ModelLibrary.load(tmp_path)


def test_blending_needs_weights():
    with pytest.raises(RecognitionInputError, match="no blending weights"):
        Recognizer(tiny_library(), config=DetectionConfig(blending=True))
