"""Query features of one candidate cluster (Section 2.2.3 at test time): dense SIFT on a
stride grid (or at SIFT keypoints), colour (features.color_of) on a finer grid and shape
context on edge points, each with the observed 3-D point of its pixel; and the cluster's
metafeatures (Table 2.2, items 1-3)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from .config import DetectionConfig, FeatureConfig
from .features import (
    DenseSift,
    cell_pixels,
    color_of,
    edge_points,
    gray_of,
    keypoint_pixels,
    shape_context,
)
from .geometry import voxel_count
from .timing import StepTimes
from .training import masked_crop


@dataclass(frozen=True)
class QuerySet:
    points: np.ndarray        # (n, 3) camera frame
    descriptors: np.ndarray   # (n, D)

    def __len__(self) -> int:
        return len(self.points)


@dataclass(frozen=True)
class ClusterQueries:
    mask: np.ndarray          # (H, W) bool, the cluster's pixels
    sift: QuerySet
    color: QuerySet
    shape: QuerySet
    saturation: float         # median HSV saturation, 0..1
    gradient_fraction: float  # fraction of pixels with gradient magnitude > 10
    voxels: int               # 0.5 cm voxels the cluster's points occupy

    @property
    def centroid(self) -> np.ndarray:
        return self.color.points.mean(axis=0) if len(self.color) else np.zeros(3)


def _grid(mask: np.ndarray, stride: int, offset: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(mask)
    keep = ((rows + offset) % stride == 0) & ((cols + offset) % stride == 0)
    return rows[keep], cols[keep]


def cluster_queries(rgb: np.ndarray, xyz: np.ndarray, mask: np.ndarray, fx: float,
                    features: FeatureConfig, config: DetectionConfig,
                    grid_offset: int = 0, times: StepTimes | None = None) -> ClusterQueries:
    """The cluster's query features; ``times`` gets the seconds of each modality (the
    crop and grey image count to SIFT, which needs them first)."""
    times = times if times is not None else StepTimes()
    start = time.perf_counter()
    width = mask.shape[1]
    crop, window = masked_crop(rgb, mask, config.pixels(config.mask_border_px, width))
    local_mask = mask[window]
    points = xyz[window]
    gray = gray_of(crop)
    sift = DenseSift(gray)
    if config.keypoint_queries:
        rows, cols = keypoint_pixels(gray, local_mask)
    else:
        rows, cols = _grid(local_mask, config.pixels(config.query_stride_px, width), grid_offset)
    desc, energy = sift.describe(rows, cols, cell_pixels(points[rows, cols, 2], fx, features))
    textured = energy >= features.sift_min_contrast * config.query_contrast_share
    sift_set = QuerySet(points[rows[textured], cols[textured]].astype(np.float64),
                        desc[textured])
    start = times.add("Feature extraction, SIFT", start)
    c_rows, c_cols = _grid(local_mask, config.pixels(config.color_stride_px, width),
                            grid_offset)
    # per pixel, so only the sampled ones are converted
    color_set = QuerySet(points[c_rows, c_cols].astype(np.float64),
                         color_of(crop[c_rows, c_cols], features))
    start = times.add("Feature extraction, color", start)
    if config.use_shape:
        edges = edge_points(gray, local_mask, features.shape_edge_step_px)
        shape = shape_context(edges.rows, edges.cols, points[edges.rows, edges.cols, 2], fx,
                              features)
        shape_set = QuerySet(points[edges.rows, edges.cols].astype(np.float64), shape)
    else:
        shape_set = QuerySet(np.zeros((0, 3)), np.zeros((0, 1), np.float32))
    start = times.add("Feature extraction, shape", start)
    hsv = cv2.cvtColor(crop, cv2.COLOR_RGB2HSV)
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3) / 4.0
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3) / 4.0
    magnitude = np.sqrt(gx * gx + gy * gy)[local_mask]
    cluster_points = points[local_mask]
    queries = ClusterQueries(
        mask, sift_set, color_set, shape_set,
        float(np.median(hsv[..., 1][local_mask])) / 255.0,
        float((magnitude > 10).mean()) if magnitude.size else 0.0,
        voxel_count(cluster_points.astype(np.float64), 0.005))
    times.add("Metafeatures", start)
    return queries
