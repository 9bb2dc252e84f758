"""The bundled point cloud filter and the source's implementer example, called the way the
source's end-user example does."""

from __future__ import annotations

import io
import tarfile

import numpy as np
import pytest

import brass


def table_scene(h=60, w=80):
    """An organized cloud: a table at z=1 and a 'gripper' block hovering at z=0.5."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    depth = np.ones((h, w), np.float32)
    depth[10:20, 10:20] = 0.5
    xyz = np.dstack([(u - w / 2) / 60 * depth, (v - h / 2) / 60 * depth, depth])
    rgb = np.full((h, w, 3), 90, np.uint8)
    return brass.PointCloud(xyz=xyz, rgb=rgb, frame="camera",
                            intrinsics=brass.CameraIntrinsics(w, h, 60, 60, w / 2, h / 2))


def test_self_occlusion_filter_keeps_image_structure(platform):
    service = platform.connect("brass://brass/pointcloud_filter")
    scene = table_scene()
    gripper = scene.xyz[10:20, 10:20].reshape(-1, 3)
    centre = (gripper.min(axis=0) + gripper.max(axis=0)) / 2
    size = gripper.max(axis=0) - gripper.min(axis=0)
    cloud, removed = service.remove_robot(scene, [brass.Pose(centre, frame="camera")],
                                          size[None, :], 0.01, True)
    assert removed == 100
    assert cloud.organized and cloud.shape == (60, 80) and cloud.intrinsics == scene.intrinsics
    assert np.isnan(cloud.xyz[10:20, 10:20]).all()
    assert np.isfinite(cloud.xyz[30:, :]).all()


def test_filters_in_unorganized_mode_and_voxel_grid(platform):
    service = platform.connect("brass://brass/pointcloud_filter", encoding="verbose")
    scene = table_scene()
    cropped, removed = service.crop(scene, [-2, -2, 0.9], [2, 2, 1.1], False)
    assert not cropped.organized and len(cropped) == 60 * 80 - 100 and removed == 100
    down = service.voxel_downsample(cropped, 0.1)
    assert 0 < len(down) < len(cropped)
    outliers = brass.PointCloud(xyz=np.vstack([cropped.xyz, [[50, 50, 50]]]))
    kept, removed = service.remove_outliers(outliers, 8, 2.0, False)
    assert removed >= 1 and len(kept) == len(outliers) - removed


def test_filter_bad_arguments_are_422(platform):
    service = platform.connect("brass://brass/pointcloud_filter")
    with pytest.raises(brass.ValidationError, match="voxel_size"):
        service.voxel_downsample(table_scene(), -1.0)
    with pytest.raises(brass.ValidationError, match="link_sizes|box_sizes"):
        service.remove_robot(table_scene(), [brass.Pose(frame="camera")], np.ones((2, 3)),
                             0.0, True)


def test_source_example_serves_with_a_dataset_mapping(platform):
    from example_service import InstanceRecognition

    rng = np.random.default_rng(3)
    mug = rng.uniform([0, 0, 1], [0.05, 0.05, 1.05], size=(40, 3)).astype(np.float32)
    bowl = rng.uniform([0.3, 0, 1], [0.35, 0.05, 1.05], size=(40, 3)).astype(np.float32)
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as archive:
        for label, points in (("mug", mug), ("bowl", bowl)):
            data = io.BytesIO()
            np.save(data, points)
            info = tarfile.TarInfo(f"objects/{label}.npy")
            info.size = len(data.getvalue())
            archive.addfile(info, io.BytesIO(data.getvalue()))
    with platform.http() as http:
        assert http.put("/v1/datasets/YCB/kitchen", content=buffer.getvalue()).status_code == 200
    platform.load(InstanceRecognition, "example/instance_recognition", version="1.0.0")

    service = brass.connect("brass://example/instance_recognition",
                            data_mapping={"candidate_objects": "YCB/kitchen"},
                            gateway=platform.url, token=platform.token)
    scene = brass.PointCloud(xyz=np.vstack([mug, rng.uniform(-1, 1, (500, 3))]).astype(
        np.float32), frame="camera")
    poses, labels = service.detect_objects(scene)
    assert labels == ["mug"]
    assert np.allclose(poses[0].position, mug.mean(axis=0), atol=1e-5)
    assert poses[0].frame == "camera"
