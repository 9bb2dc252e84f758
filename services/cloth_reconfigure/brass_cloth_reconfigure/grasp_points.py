"""Grasp points on the observed contour (section 3.2.4 of the source): simulate the current
grasp state, extract its contour, align it to the observed contour by DTW, find the
simulated contour points of the next state's two vertices, and follow the alignment to the
observed contour ("We then find the two pixels in the predicted contour corresponding to
points g_b^l and g_b^r. Next, we follow the alignment to get the corresponding pixels in
the actual contour").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from brass_cloth.contour import canonical, configuration_contour, features
from brass_cloth.dtw import dtw_alignment, follow_alignment


@dataclass(frozen=True)
class GraspPoints:
    points: np.ndarray            # 2×2 (u, v) on the observed contour: left, right
    contour_indices: tuple[int, int]
    simulated_contour: np.ndarray
    observed_contour: np.ndarray
    alignment: list[tuple[int, int]]


def locate_grasp_points(positions: np.ndarray, faces: np.ndarray, separation: float,
                        targets: tuple[int, int], observed: np.ndarray) -> GraspPoints:
    """Where on the observed contour (gripper-plane metres) to grasp ``targets``."""
    left_uv = np.array([separation / 2, 0.0])
    simulated = configuration_contour(positions, faces, left_uv)
    seen = canonical(observed, left_uv)
    path = dtw_alignment(features(simulated), features(seen))
    indices = []
    for vertex in targets:
        nearest = int(np.argmin(np.linalg.norm(simulated - positions[vertex, 1:3], axis=1)))
        indices.append(follow_alignment(path, nearest))
    return GraspPoints(seen[indices], (indices[0], indices[1]), simulated, seen, path)
