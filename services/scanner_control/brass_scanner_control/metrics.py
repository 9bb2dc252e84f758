"""Mesh accuracy: Chamfer distance and F-score at a distance threshold between a
reconstructed and a true surface, both sampled uniformly by area."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class SurfaceScore:
    chamfer_m: float                     # mean of both directions' mean distances
    accuracy_m: float                    # reconstruction -> truth, mean
    completeness_m: float                # truth -> reconstruction, mean
    fscore: dict[float, float]           # threshold (m) -> F


def sample_surface(vertices: np.ndarray, triangles: np.ndarray, count: int,
                   seed: int = 0) -> np.ndarray:
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                     o3d.utility.Vector3iVector(triangles))
    o3d.utility.random.seed(seed)
    return np.asarray(mesh.sample_points_uniformly(count).points)


def surface_score(reconstructed: np.ndarray, truth: np.ndarray,
                  thresholds: tuple[float, ...] = (0.002, 0.005)) -> SurfaceScore:
    """Scores of point samples ``reconstructed`` against ``truth`` (both (N, 3), metres)."""
    d_rec = cKDTree(truth).query(reconstructed)[0]
    d_true = cKDTree(reconstructed).query(truth)[0]
    fscore = {}
    for tau in thresholds:
        precision, recall = (d_rec < tau).mean(), (d_true < tau).mean()
        fscore[tau] = float(2 * precision * recall / max(precision + recall, 1e-12))
    return SurfaceScore(float((d_rec.mean() + d_true.mean()) / 2), float(d_rec.mean()),
                        float(d_true.mean()), fscore)
