"""Joint calibration (Section 4.2) from a small simulated calibration capture: Zhang +
solvePnP initialisation, the joint optimisation, errors against the simulator's truth, and a
board that cannot be found."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from brass_scanner_control import camera_model as cm
from brass_scanner_control.calibration import calibrate
from brass_scanner_control.calibration_capture import capture_calibration
from brass_scanner_control.chessboard import Board
from brass_scanner_control.errors import ChessboardNotFoundError, LayoutError, ScanInputError
from brass_scanner_control.sim import SimSettings
from brass_scanner_control.sim.rig import CALIBRATION_BOARD, build_calibration_rig
from brass_scanner_control.store import LocalFolder
from scanner_fixtures import small_settings

BOARD = Board(CALIBRATION_BOARD.inner, CALIBRATION_BOARD.square_m)
PLACEMENTS = 6


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    settings = small_settings(canon_scale=0.15, carmine_rgb_scale=0.5, depth_scale=1.0)
    sim, place_board, _ = build_calibration_rig(settings, PLACEMENTS)
    folder = tmp_path_factory.mktemp("calibration")
    capture_calibration(sim.rig, LocalFolder(folder), PLACEMENTS, place_board)
    return folder, sim


def centre(H_from_ref: np.ndarray) -> np.ndarray:
    return -H_from_ref[:3, :3].T @ H_from_ref[:3, 3]


def centre_errors(result, sim) -> dict[str, float]:
    cal = result.calibration
    errors = {name: np.linalg.norm(centre(cam.H_from_ref) - centre(sim.truth.H_from_ref(name)))
              for name, cam in cal.cameras.items()}
    errors.update({f"{name}_ir": np.linalg.norm(centre(dep.H_ir_from_ref)
                                                - centre(sim.truth.H_from_ref(f"{name}_ir")))
                   for name, dep in cal.depth.items()})
    return errors


@pytest.mark.slow
def test_joint_calibration_recovers_the_rig(captured):
    """Two mounts and six placements (the benchmark runs five mounts and more placements;
    its numbers are the accuracy claims): the joint solve must beat its Zhang + solvePnP
    start on every camera and land within a centimetre and 1.5% of focal length."""
    folder, sim = captured
    start = calibrate(LocalFolder(folder), BOARD, joint=False)
    result = calibrate(LocalFolder(folder), BOARD)
    assert set(result.cameras) == {"N3", "N5", "NP3", "NP3_ir", "NP5", "NP5_ir"}
    for name, report in result.cameras.items():
        # Every image is accounted for; a board held facing the overhead mount can fill
        # more than N5's short side, so one placement may be missed.
        assert report.views + len(report.missed) == PLACEMENTS, name
        assert report.views >= PLACEMENTS - 1, name
        assert report.rms_final_px < 0.5, name
        if name != "NP5":  # the start placed the boards where NP5 sees them best
            assert report.rms_final_px < report.rms_initial_px, name
    before, after = centre_errors(start, sim), centre_errors(result, sim)
    for name in after:
        if name != "NP5":
            assert after[name] < min(0.01, before[name]), (name, after[name], before[name])
    for name, cam in result.calibration.cameras.items():
        assert cam.K[0, 0] == pytest.approx(sim.truth.cameras[name].intrinsics.fx, rel=0.015)
    for dep in result.calibration.depth.values():
        np.testing.assert_allclose(dep.depth_K[:2, 2] - dep.ir_K[:2, 2], (-4.8, -3.9))
    assert result.cost_final < result.cost_initial
    assert "joint px" in result.table()


def test_a_camera_that_never_sees_the_board_is_named(captured, tmp_path):
    folder, _ = captured
    for path in (folder / "calibration").iterdir():
        target = tmp_path / "calibration" / path.name
        target.parent.mkdir(exist_ok=True)
        data = path.read_bytes()
        if path.name.startswith("N3_"):
            data = cv2.imencode(".png", np.zeros((20, 30), np.uint8))[1].tobytes()
        target.write_bytes(data)
    with pytest.raises(ChessboardNotFoundError,
                       match=r"cameras \[.N3.\]: the board was found in none"):
        calibrate(LocalFolder(tmp_path), BOARD, joint=False)


def test_no_calibration_images_and_too_few_placements_are_refused(tmp_path):
    with pytest.raises(LayoutError, match="no calibration images"):
        calibrate(LocalFolder(tmp_path), BOARD)
    sim, place_board, _ = build_calibration_rig(small_settings(), 2)
    with pytest.raises(ScanInputError, match="at least 3 board placements"):
        capture_calibration(sim.rig, LocalFolder(tmp_path), 2, place_board)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_reference_camera_sees_boards_that_fix_its_principal_point(seed):
    """NP5 is the frame of every extrinsic, so an error in its principal point turns the
    whole rig about it. Its own views must pin that point down: boards tilted both ways
    along the arc, not all leaning toward the low cameras (then Zhang on NP5 alone was
    tens of pixels off). Measured on the true corners of the boards NP5 sees fully, at
    the detector's 0.2 px error (benchmark settings: colour x0.5, 16 placements)."""
    settings = SimSettings(canon_scale=0.25, carmine_rgb_scale=0.5, seed=seed)
    sim, _, poses = build_calibration_rig(settings, 16)
    truth = sim.truth.cameras["NP5"]
    K, w, h = truth.intrinsics.K, truth.intrinsics.width, truth.intrinsics.height
    obj = CALIBRATION_BOARD.object_points()
    rng = np.random.default_rng(seed)
    images = []
    for pose in poses:
        H = np.linalg.inv(truth.world_from_camera) @ pose
        points = cm.apply(H, obj)
        uv = points @ K.T
        uv = uv[:, :2] / uv[:, 2:]
        facing = H[:3, 2] @ points.mean(axis=0) / np.linalg.norm(points.mean(axis=0))
        inside = (uv > 0).all() and (uv[:, 0] < w - 1).all() and (uv[:, 1] < h - 1).all()
        if inside and abs(facing) > np.cos(np.radians(70)):
            images.append((uv + rng.normal(0, 0.2, uv.shape)).astype(np.float32))
    assert len(images) >= 10
    _, K_est, _, _, _ = cv2.calibrateCamera([obj.astype(np.float32)] * len(images), images,
                                            (w, h), None, None, flags=cv2.CALIB_FIX_K3)
    assert np.abs(K_est[:2, 2] - K[:2, 2]).max() < 3.0
