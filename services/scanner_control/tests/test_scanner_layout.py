"""The BigBIRD/YCB layout: file names, formats (h5 depth in 100 um units, P4 masks, PCD/PLY),
calibration keys (ours and the older ones of downloaded objects), and clear errors for
missing or corrupt files and paths that leave the dataset."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from brass_scanner_control import formats
from brass_scanner_control.calibration_model import (
    CameraCalibration,
    DepthCalibration,
    RigCalibration,
    depth_K_from_ir,
)
from brass_scanner_control.errors import LayoutError, MissingViewError, ScanInputError
from brass_scanner_control.layout import (
    MERGED_CLOUD,
    ObjectReader,
    ObjectWriter,
    TablePose,
    angle_name,
    mask_path,
)
from brass_scanner_control.store import LocalFolder, relative_path

K = np.array([[570.0, 0, 320], [0, 571, 240], [0, 0, 1]])


def calibration() -> RigCalibration:
    H = np.eye(4)
    H[:3, 3] = (0.1, 0.0, 0.02)
    return RigCalibration(
        cameras={"NP5": CameraCalibration(K, np.zeros(5), np.eye(4), 1280, 1024),
                 "N1": CameraCalibration(K * 2, np.array([0.1, 0, 0, 0, 0]), H, 4272, 2848)},
        depth={"NP5": DepthCalibration(K, np.zeros(5), depth_K_from_ir(K), H, 1.01, -0.002,
                                       640, 480)})


def test_views_round_trip(tmp_path):
    store = LocalFolder(tmp_path)
    writer, reader = ObjectWriter(store), ObjectReader(store)
    rows, cols = np.mgrid[0:48, 0:64]
    rgb = np.stack([rows * 5, cols * 4, np.full_like(rows, 90)], -1).astype(np.uint8)
    depth = np.full((48, 64), 7500, np.uint16)
    depth[0, 0] = 0
    writer.rgb("NP5", 3, rgb)
    writer.depth("NP5", 3, depth)
    writer.depth("NP5", 0, depth)
    assert sorted(store.listdir("")) == ["NP5_0.h5", "NP5_3.h5", "NP5_3.jpg"]
    assert reader.angles() == [0, 3]
    assert np.abs(reader.rgb("NP5", 3).astype(int) - rgb).mean() < 3  # JPEG
    with h5py.File(tmp_path / "NP5_3.h5") as f:   # what BigBIRD tools read
        assert f["depth"].dtype == np.uint16
        np.testing.assert_array_equal(f["depth"][:], depth)
    metres = formats.units_to_depth(reader.depth_units("NP5", 3))
    assert np.isnan(metres[0, 0]) and metres[1, 1] == pytest.approx(0.75)


def test_masks_are_binary_pbm_with_the_object_black(tmp_path):
    store = LocalFolder(tmp_path)
    mask = np.zeros((5, 11), bool)
    mask[1:3, 2:9] = True
    ObjectWriter(store).mask("N2", 6, mask)
    data = (tmp_path / mask_path("N2", 6)).read_bytes()
    assert data.startswith(b"P4\n11 5\n")
    np.testing.assert_array_equal(ObjectReader(store).mask("N2", 6), mask)
    assert formats.decode_pbm(b"P1\n# c\n3 2\n1 0 1\n0 1 0\n", "x").tolist() == [
        [True, False, True], [False, True, False]]


def test_calibration_poses_and_clouds_round_trip(tmp_path):
    store = LocalFolder(tmp_path)
    writer, reader = ObjectWriter(store), ObjectReader(store)
    writer.calibration(calibration())
    with h5py.File(tmp_path / "calibration.h5") as f:
        assert {"H_N1_from_NP5", "H_NP5_ir_from_NP5", "N1_rgb_K", "N1_rgb_d", "NP5_ir_K",
                "NP5_depth_K", "NP5_ir_depth_scale", "NP5_ir_depth_bias"} <= set(f)
    back = reader.calibration()
    np.testing.assert_allclose(back.cameras["N1"].H_from_ref, calibration().cameras["N1"]
                               .H_from_ref)
    assert back.depth["NP5"].depth_scale == pytest.approx(1.01)
    np.testing.assert_allclose(back.depth["NP5"].depth_K[:2, 2], [315.2, 236.1])
    pose = TablePose(np.eye(4), np.array([0.1, 0.05, 0.0]))
    writer.table_pose(9, pose)
    assert (tmp_path / "poses" / "NP5_9_pose.h5").is_file()
    np.testing.assert_allclose(reader.table_pose(9).board_frame_offset, [0.1, 0.05, 0])
    points = np.random.default_rng(1).random((50, 3))
    colors = np.full((50, 3), 200, np.uint8)
    writer.cloud(MERGED_CLOUD, points, colors)
    writer.cloud("clouds/NP5_9.pcd", points, None)
    got, got_colors = reader.cloud(MERGED_CLOUD)
    np.testing.assert_allclose(got, points, atol=1e-6)
    assert (got_colors == 200).all()
    assert reader.cloud("clouds/NP5_9.pcd")[1] is None


def test_older_calibration_keys_of_downloaded_objects(tmp_path):
    """A BigBIRD download: depth scale under ``NP{n}_depth_scale``, no IR distortion, no
    depth K and no sizes."""
    with h5py.File(tmp_path / "calibration.h5", "w") as f:
        f["NP5_rgb_K"] = K
        f["NP5_rgb_d"] = np.zeros(5)
        f["NP5_ir_K"] = K
        f["H_NP5_ir_from_NP5"] = np.eye(4)
        f["NP5_depth_scale"] = np.array([[0.98]])
    cal = ObjectReader(LocalFolder(tmp_path)).calibration()
    assert cal.depth["NP5"].depth_scale == pytest.approx(0.98)
    np.testing.assert_allclose(cal.depth["NP5"].depth_K, depth_K_from_ir(K))
    np.testing.assert_allclose(cal.cameras["NP5"].H_from_ref, np.eye(4))


def test_missing_and_corrupt_files_are_named(tmp_path):
    store = LocalFolder(tmp_path)
    reader = ObjectReader(store)
    with pytest.raises(MissingViewError, match=r"NP3_42\.h5: view is missing"):
        reader.depth_units("NP3", 42)
    (tmp_path / "NP3_42.h5").write_bytes(b"not hdf5")
    with pytest.raises(LayoutError, match=r"NP3_42\.h5: not a readable HDF5"):
        reader.depth_units("NP3", 42)
    (tmp_path / "NP3_42.h5").write_bytes(formats.encode_h5({"rgb": np.zeros((2, 2))}))
    with pytest.raises(LayoutError, match="has no dataset 'depth'"):
        reader.depth_units("NP3", 42)
    nan_depth = np.full((4, 4), np.nan, np.float32)
    (tmp_path / "NP3_42.h5").write_bytes(formats.encode_h5({"depth": nan_depth}))
    with pytest.raises(LayoutError, match=r"NP3_42\.h5: 'depth' should be a 2-D integer"):
        reader.depth_units("NP3", 42)
    with pytest.raises(LayoutError, match="expected uint16 depth units"):
        ObjectWriter(store).depth("NP3", 42, nan_depth)
    (tmp_path / "NP3_42.jpg").write_bytes(b"\xff\xd8 truncated")
    with pytest.raises(LayoutError, match=r"NP3_42\.jpg: not a readable image"):
        reader.rgb("NP3", 42)
    with pytest.raises(LayoutError, match=r"calibration\.h5"):
        reader.calibration()


def test_paths_and_angles_are_checked():
    for bad in ("../outside", "a/../../b", ""):
        with pytest.raises(ScanInputError, match="inside the dataset|relative path"):
            relative_path(bad)
    assert relative_path("/obj/NP1_0.h5") == "obj/NP1_0.h5"
    assert angle_name(357) == "357"
    with pytest.raises(ScanInputError, match="whole number of degrees"):
        angle_name(1.5)
