"""Pose-based verification of Algorithm 2: under a candidate pose, how many query features
have a model feature of the same modality within epsilon_3D whose descriptor lies within
epsilon_d."""

from __future__ import annotations

import numpy as np

from .geometry import invert, transform
from .model import FeatureModel

NEIGHBOURS = 12


def verify(model: FeatureModel, camera_from_object: np.ndarray, points: np.ndarray,
           descriptors: np.ndarray, epsilon_3d: float, epsilon_d: float) -> int:
    """s^d for query features at camera-frame ``points`` with ``descriptors``."""
    if len(points) == 0 or len(model) == 0:
        return 0
    local = transform(invert(camera_from_object), points)
    k = min(NEIGHBOURS, len(model))
    dist, index = model.tree.query(local, k=k, distance_upper_bound=epsilon_3d)
    if k == 1:
        dist, index = dist[:, None], index[:, None]
    near = np.isfinite(dist)
    if not near.any():
        return 0
    rows, cols = np.nonzero(near)
    gap = np.linalg.norm(model.descriptors[index[rows, cols]] - descriptors[rows], axis=1)
    matched = np.zeros(len(points), bool)
    matched[rows[gap < epsilon_d]] = True
    return int(matched.sum())
