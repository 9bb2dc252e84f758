"""The pinhole camera with OpenCV's distortion (k1, k2, p1, p2; k3 fixed at 0), in numpy so
the joint calibration can evaluate it inside ``least_squares``; and rigid transforms as
(rotation vector, translation)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

INTRINSICS = 8  # fx, fy, cx, cy, k1, k2, p1, p2


def pack_intrinsics(K: np.ndarray, d: np.ndarray) -> np.ndarray:
    d = np.asarray(d, float).ravel()
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], d[0], d[1], d[2], d[3]])


def unpack_intrinsics(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K = np.array([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]])
    return K, np.array([p[4], p[5], p[6], p[7], 0.0])


def distort(xy: np.ndarray, p: np.ndarray) -> np.ndarray:
    x, y = xy[:, 0], xy[:, 1]
    k1, k2, p1, p2 = p[4], p[5], p[6], p[7]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], 1)


def project(points_cam: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points (N, 3)."""
    z = points_cam[:, 2:3]
    xy = distort(points_cam[:, :2] / np.where(np.abs(z) > 1e-9, z, 1e-9), p)
    return np.stack([p[0] * xy[:, 0] + p[2], p[1] * xy[:, 1] + p[3]], 1)


def normalized(pixels: np.ndarray, p: np.ndarray, iterations: int = 6) -> np.ndarray:
    """Undistorted normalised coordinates (N, 2) of pixels (fixed-point inversion)."""
    distorted = np.stack([(pixels[:, 0] - p[2]) / p[0], (pixels[:, 1] - p[3]) / p[1]], 1)
    xy = distorted.copy()
    for _ in range(iterations):
        xy = xy + (distorted - distort(xy, p))
    return xy


def transform(rt: np.ndarray) -> np.ndarray:
    """4x4 from (rotation vector, translation) (6,)."""
    H = np.eye(4)
    H[:3, :3] = Rotation.from_rotvec(rt[:3]).as_matrix()
    H[:3, 3] = rt[3:6]
    return H


def pack_transform(H: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(H[:3, :3]).as_rotvec(), H[:3, 3]])


def apply(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ H[:3, :3].T + H[:3, 3]
