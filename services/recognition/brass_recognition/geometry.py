"""Small geometric building blocks: rigid transforms from correspondences (batched Kabsch),
voxel-grid averaging, plane fitting by RANSAC and normals of organized clouds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse


def transform(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ pose[:3, :3].T + pose[:3, 3]


def invert(pose: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = pose[:3, :3].T
    out[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return out


def kabsch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rigid transforms (B, 4, 4) taking ``source`` (B, n, 3) onto ``target`` (B, n, 3) in
    the least-squares sense."""
    cs = source.mean(axis=1, keepdims=True)
    ct = target.mean(axis=1, keepdims=True)
    h = np.einsum("bni,bnj->bij", source - cs, target - ct)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", vt.transpose(0, 2, 1),
                                        u.transpose(0, 2, 1))))
    fix = np.ones((len(source), 3))
    fix[:, 2] = d
    rotation = np.einsum("bji,bj,bkj->bik", vt, fix, u)
    out = np.tile(np.eye(4), (len(source), 1, 1))
    out[:, :3, :3] = rotation
    out[:, :3, 3] = ct[:, 0] - np.einsum("bij,bj->bi", rotation, cs[:, 0])
    return out


@dataclass(frozen=True)
class VoxelGroups:
    """Points grouped by voxel: ``inverse`` maps each point to its voxel."""

    inverse: np.ndarray
    count: int

    def mean(self, values: np.ndarray) -> np.ndarray:
        n = len(self.inverse)
        m = sparse.csr_matrix((np.ones(n, np.float32), (self.inverse, np.arange(n))),
                              shape=(self.count, n))
        sums = np.asarray(m @ values.astype(np.float32))
        counts = np.asarray(m.sum(axis=1)).ravel()
        return (sums / counts[:, None]).astype(np.float32)


def voxel_groups(points: np.ndarray, leaf: float) -> VoxelGroups:
    keys = np.floor(points / leaf).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    return VoxelGroups(inverse, int(inverse.max()) + 1 if len(inverse) else 0)


def voxel_count(points: np.ndarray, leaf: float) -> int:
    if len(points) == 0:
        return 0
    return len(np.unique(np.floor(points / leaf).astype(np.int64), axis=0))


@dataclass(frozen=True)
class Plane:
    normal: np.ndarray      # unit
    offset: float           # normal . p + offset = 0 on the plane
    inliers: int

    def distance(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset


def fit_plane(points: np.ndarray, distance: float, iterations: int,
              rng: np.random.Generator) -> Plane | None:
    """The plane with most inliers among ``iterations`` random triples, refined by least
    squares on its inliers."""
    if len(points) < 3:
        return None
    triples = points[rng.integers(0, len(points), size=(iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    good = length > 1e-9
    if not good.any():
        return None
    normals = normals[good] / length[good, None]
    offsets = -np.einsum("ij,ij->i", normals, triples[good, 0])
    sample = points[rng.integers(0, len(points), size=min(len(points), 3000))]
    counts = (np.abs(sample @ normals.T + offsets) < distance).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = np.abs(points @ normals[best] + offsets[best]) < distance
    centre = points[inliers].mean(axis=0)
    _, _, vt = np.linalg.svd(points[inliers] - centre, full_matrices=False)
    normal = vt[2]
    plane = Plane(normal, float(-normal @ centre), 0)
    count = int((np.abs(plane.distance(points)) < distance).sum())
    return Plane(normal, plane.offset, count)


def organized_normals(xyz: np.ndarray) -> np.ndarray:
    """Per-pixel normals (H, W, 3) of an organized cloud from neighbour differences,
    pointing towards the camera; NaN where a neighbour is missing."""
    dx = np.full_like(xyz, np.nan)
    dy = np.full_like(xyz, np.nan)
    dx[:, 1:-1] = xyz[:, 2:] - xyz[:, :-2]
    dy[1:-1] = xyz[2:] - xyz[:-2]
    normal = np.cross(dx, dy)
    normal /= np.linalg.norm(normal, axis=2, keepdims=True)
    flip = np.einsum("hwi,hwi->hw", normal, xyz) > 0
    normal[flip] *= -1
    return normal


def rotation_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(rotation).as_quat())
