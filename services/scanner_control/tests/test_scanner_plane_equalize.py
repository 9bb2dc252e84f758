"""Plane equalisation (Section 4.3.2): noisy board poses on a turntable become poses with one
shared normal and centres on one circle."""

from __future__ import annotations

import numpy as np
import pytest
from brass_scanner_control.errors import ScanInputError
from brass_scanner_control.plane_equalize import fit_circle, plane_equalize, rotation_between
from scipy.spatial.transform import Rotation


def turntable_poses(n: int, rng: np.random.Generator, angle_noise_deg: float,
                    depth_noise_m: float):
    axis_tilt = Rotation.from_euler("x", 170, degrees=True)  # the camera looks down
    centre = np.array([0.02, -0.01, 0.8])
    R, t, R_true, t_true = [], [], [], []
    for k in range(n):
        turn = Rotation.from_euler("z", 360 * k / n, degrees=True)
        true_R = (axis_tilt * turn).as_matrix()
        true_t = centre + axis_tilt.apply(turn.apply([0.15, 0.0, 0.0]))
        noise = Rotation.from_rotvec(np.deg2rad(rng.normal(0, angle_noise_deg, 3)))
        R.append(noise.as_matrix() @ true_R)
        t.append(true_t + true_R[:, 2] * rng.normal(0, depth_noise_m))
        R_true.append(true_R)
        t_true.append(true_t)
    return np.array(R), np.array(t), np.array(R_true), np.array(t_true), centre


def test_normals_are_shared_and_centres_lie_on_the_circle():
    rng = np.random.default_rng(0)
    R, t, R_true, t_true, centre = turntable_poses(120, rng, 1.0, 0.003)
    R_eq, t_eq, circle = plane_equalize(R, t)
    normals = R_eq[:, :, 2]
    assert np.abs(normals - normals[0]).max() < 1e-9
    assert np.linalg.norm(circle.center - centre) < 1e-3
    assert circle.radius == pytest.approx(0.15, abs=1e-3)
    radial = np.linalg.norm(t_eq - circle.center, axis=1)
    np.testing.assert_allclose(radial, circle.radius, atol=1e-9)
    assert np.abs((t_eq - circle.center) @ circle.normal).max() < 1e-9
    raw_err = np.linalg.norm(t - t_true, axis=1).mean()
    eq_err = np.linalg.norm(t_eq - t_true, axis=1).mean()
    assert eq_err < raw_err / 3
    raw_angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", R[:, :, 2],
                                                        R_true[:, :, 2]), -1, 1))).mean()
    eq_angle = np.degrees(np.arccos(np.clip(normals @ R_true[0, :, 2], -1, 1))).mean()
    assert eq_angle < raw_angle / 3
    for Ri in R_eq:
        np.testing.assert_allclose(Ri @ Ri.T, np.eye(3), atol=1e-9)


def test_rotation_between_handles_opposite_vectors():
    a = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(rotation_between(a, -a) @ a, -a, atol=1e-12)
    b = np.array([0.0, 0.6, 0.8])
    np.testing.assert_allclose(rotation_between(a, b) @ a, b, atol=1e-12)


def test_too_few_or_bad_poses_are_refused():
    with pytest.raises(ScanInputError, match="at least 3"):
        fit_circle(np.zeros((2, 3)))
    with pytest.raises(ScanInputError, match=r"\(n, 3, 3\)"):
        plane_equalize(np.zeros((4, 3)), np.zeros((4, 3)))
    R = np.stack([np.eye(3)] * 4)
    t = np.zeros((4, 3))
    t[0, 0] = np.nan
    with pytest.raises(ScanInputError, match="finite"):
        plane_equalize(R, t)
