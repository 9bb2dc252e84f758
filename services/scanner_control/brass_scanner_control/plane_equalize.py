"""Plane equalisation of the turntable board poses (Section 4.3.2).

All board normals (third rotation columns) are replaced by one shared normal, and each
rotation is corrected by the smallest rotation taking its normal to it (about R_i[3] x u).
The source defines u as the least eigenvector of the normals' covariance minimising
sum (u . R_i[3])^2; read literally that u is *orthogonal* to the normals, while the stated
aim is that all normals match. We take the vector the normals agree on: the least
eigenvector of sum (I - n n^T), which minimises sum |n_i - (u . n_i) u|^2, the normals'
squared distances from the line of u. The centres are projected onto the least-squares
circle through them: fit a plane, fit a circle in its basis (algebraic fit refined by
Gauss-Newton on the geometric distances), and project each centre onto that circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ScanInputError


@dataclass(frozen=True)
class Circle:
    center: np.ndarray   # (3,)
    normal: np.ndarray   # (3,) unit, the plane of the circle
    radius: float


def shared_normal(normals: np.ndarray) -> np.ndarray:
    """The unit vector closest (in the least-squares sense) to all ``normals``, signed like
    their mean."""
    scatter = normals.T @ normals
    _, vectors = np.linalg.eigh(np.eye(3) * len(normals) - scatter)
    u = vectors[:, 0]
    return u if u @ normals.sum(axis=0) >= 0 else -u


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit ``a`` to unit ``b`` (about ``a x b``)."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        perp /= np.linalg.norm(perp)
        return 2 * np.outer(perp, perp) - np.eye(3)
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def rotations_to(normals: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(n, 3, 3): for each unit normal the smallest rotation taking it to ``u`` (Rodrigues'
    formula, all at once; :func:`rotation_between` for one pair, opposite vectors too)."""
    axis = np.cross(normals, u)
    s = np.linalg.norm(axis, axis=1)
    c = normals @ u
    if (s < 1e-12).any():
        return np.stack([rotation_between(n, u) for n in normals])
    k = axis / s[:, None]
    K = np.zeros((len(k), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    return np.eye(3) + s[:, None, None] * K + (1 - c)[:, None, None] * (K @ K)


def fit_circle(points: np.ndarray) -> Circle:
    """Least-squares circle through 3-D ``points`` (at least 3, not collinear)."""
    if len(points) < 3:
        raise ScanInputError(f"poses: a circle needs at least 3 board centres, got "
                             f"{len(points)}")
    mean = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - mean, full_matrices=False)
    e1, e2, normal = vt[0], vt[1], vt[2]
    xy = np.stack([(points - mean) @ e1, (points - mean) @ e2], 1)
    A = np.column_stack([2 * xy, np.ones(len(xy))])
    sol, *_ = np.linalg.lstsq(A, (xy ** 2).sum(1), rcond=None)
    center2 = sol[:2]
    radius = float(np.sqrt(sol[2] + center2 @ center2))
    for _ in range(5):  # Gauss-Newton on the geometric distances
        diff = xy - center2
        dist = np.linalg.norm(diff, axis=1)
        J = np.column_stack([-diff / dist[:, None], -np.ones(len(xy))])
        step, *_ = np.linalg.lstsq(J, -(dist - radius), rcond=None)
        center2, radius = center2 + step[:2], radius + float(step[2])
    return Circle(mean + center2[0] * e1 + center2[1] * e2, normal, abs(radius))


def plane_equalize(rotations: np.ndarray, translations: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, Circle]:
    """Refined (R'_i, t'_i) for board poses (R_i, t_i) (n x 3 x 3, n x 3), and the circle
    the centres were projected on. ``t_i`` should be the board centres (the point that turns
    on the circle), in the reference camera's frame."""
    R = np.asarray(rotations, np.float64)
    t = np.asarray(translations, np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3) or t.shape != (len(R), 3):
        raise ScanInputError(f"poses: expected (n, 3, 3) rotations and (n, 3) translations, "
                             f"got {R.shape} and {t.shape}")
    if not (np.isfinite(R).all() and np.isfinite(t).all()):
        raise ScanInputError("poses: rotations and translations must be finite")
    normals = R[:, :, 2] / np.linalg.norm(R[:, :, 2], axis=1, keepdims=True)
    u = shared_normal(normals)
    refined_R = rotations_to(normals, u) @ R
    circle = fit_circle(t)
    radial = t - circle.center
    radial -= np.outer(radial @ circle.normal, circle.normal)
    norms = np.linalg.norm(radial, axis=1, keepdims=True)
    refined_t = circle.center + radial / np.where(norms > 0, norms, 1) * circle.radius
    return refined_R, refined_t, circle
