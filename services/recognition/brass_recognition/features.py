"""Dense image descriptors of Section 2.2.3: SIFT at any pixel, colour per pixel (L*, and
a*, b* at a fixed luminance) and shape context on depth-scaled edge points, plus SIFT
keypoint locations for the sparse models of Section 2.3.5.

SIFT here is the dense form (as in vlfeat's dsift): gradient orientations soft-binned into
8 channels, pooled over 4x4 spatial cells with a bilinear (triangular) kernel, Gaussian
weighted, normalised, clipped at 0.2 and renormalised. Computing it by filtering whole
images is what makes "a descriptor at every pixel" affordable (OpenCV's keypoint-by-keypoint
``compute`` takes ~70 us per keypoint here, about a minute per object). The cell size is
metric: a pixel at depth z gets cells of ``fx * cell_m / z`` pixels, quantised to a few
levels, so descriptors of a near and a far view of the same patch agree. Descriptors are
upright: objects stand on a table and the camera does not roll.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .config import FeatureConfig

ORIENTATIONS = 8
CELLS = 4
SIFT_DIM = ORIENTATIONS * CELLS * CELLS
SCALE_LEVELS = np.array([2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0])


def gray_of(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)


class DenseSift:
    """SIFT descriptors of one image at arbitrary pixels and cell sizes."""

    def __init__(self, gray: np.ndarray) -> None:
        smooth = cv2.GaussianBlur(gray, (0, 0), 0.8)
        gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=1)
        gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=1)
        magnitude = np.sqrt(gx * gx + gy * gy)
        angle = (np.arctan2(gy, gx) % (2 * np.pi)) * (ORIENTATIONS / (2 * np.pi))
        low = np.floor(angle).astype(np.int32) % ORIENTATIONS
        frac = angle - np.floor(angle)
        channels = np.zeros((ORIENTATIONS, *gray.shape), np.float32)
        rows, cols = np.indices(gray.shape)
        channels[low, rows, cols] = magnitude * (1 - frac)
        channels[(low + 1) % ORIENTATIONS, rows, cols] += magnitude * frac
        self.channels = channels
        self.shape = gray.shape
        self._pooled: dict[float, np.ndarray] = {}

    def _pooled_at(self, cell_px: float) -> np.ndarray:
        if cell_px not in self._pooled:
            half = max(1, round(cell_px))
            kernel = 1.0 - np.abs(np.arange(-half + 1, half)) / half
            kernel = (kernel / kernel.sum()).astype(np.float32)
            self._pooled[cell_px] = np.stack(
                [cv2.sepFilter2D(c, -1, kernel, kernel, borderType=cv2.BORDER_REPLICATE)
                 for c in self.channels])
        return self._pooled[cell_px]

    def describe(self, rows: np.ndarray, cols: np.ndarray,
                 cell_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Descriptors (N, 128) float32 and their gradient energy (N,) at pixels."""
        levels = SCALE_LEVELS[np.abs(SCALE_LEVELS[None, :] - cell_px[:, None]).argmin(axis=1)]
        out = np.zeros((len(rows), SIFT_DIM), np.float32)
        offsets = (np.arange(CELLS) - (CELLS - 1) / 2.0)
        weight = np.exp(-(offsets[:, None] ** 2 + offsets[None, :] ** 2) / (2 * (CELLS / 2) ** 2))
        h, w = self.shape
        for level in np.unique(levels):
            pick = np.flatnonzero(levels == level)
            pooled = self._pooled_at(float(level))
            r = np.clip(np.rint(rows[pick, None] + offsets[None, :] * level), 0, h - 1)
            c = np.clip(np.rint(cols[pick, None] + offsets[None, :] * level), 0, w - 1)
            rr = r.astype(np.intp)[:, :, None]
            cc = c.astype(np.intp)[:, None, :]
            cells = pooled[:, rr, cc] * weight[None, None, :, :]      # (8, n, 4, 4)
            out[pick] = cells.transpose(1, 2, 3, 0).reshape(len(pick), SIFT_DIM)
        return normalise_sift(out)


def normalise_sift(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    norm = np.linalg.norm(raw, axis=1)
    unit = raw / np.maximum(norm, 1e-9)[:, None]
    unit = np.minimum(unit, 0.2)
    unit /= np.maximum(np.linalg.norm(unit, axis=1), 1e-9)[:, None]
    # mean gradient magnitude per cell, in grey levels per pixel / 255
    energy = norm / (CELLS * CELLS) / 255.0
    return unit.astype(np.float32), energy.astype(np.float32)


def cell_pixels(depth: np.ndarray, fx: float, config: FeatureConfig) -> np.ndarray:
    """SIFT cell size in pixels at each depth (metres)."""
    return fx * config.sift_cell_m / np.maximum(depth, 0.05)


# linear sRGB -> CIE XYZ (D65), rows X, Y, Z; the white point is where (1, 1, 1) lands
_XYZ_FROM_RGB = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722],
                          [0.0193, 0.1192, 0.9505]])
_WHITE = _XYZ_FROM_RGB.sum(axis=1)
_REFERENCE_LUMINANCE = 0.18     # mid grey: where a* and b* are read


def _lab_f(t: np.ndarray) -> np.ndarray:
    delta = 6.0 / 29.0
    return np.where(t > delta ** 3, np.cbrt(t), t / (3 * delta ** 2) + 4.0 / 29.0)


def color_of(rgb: np.ndarray, config: FeatureConfig) -> np.ndarray:
    """The colour descriptor per pixel (..., 3) float32: L* multiplied by
    ``color_lightness_weight``, then the a* and b* that the pixel's colour has when scaled
    to a fixed luminance. A brighter or dimmer light, or a face turned from it, scales the
    linear RGB by one factor, which moves L* and, in plain L*a*b*, a* and b* with it (a red
    at half the light: a* 65 -> 38); at a fixed luminance they stay put. Darker than
    ``color_dark_luminance`` a pixel's chromaticity is mostly sensor noise, so its a* and
    b* fade towards grey."""
    srgb = np.asarray(rgb, np.float64) / 255.0
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    xyz = linear @ _XYZ_FROM_RGB.T / _WHITE
    luminance = xyz[..., 1]
    lightness = 116.0 * _lab_f(luminance) - 16.0
    f = _lab_f(xyz * (_REFERENCE_LUMINANCE / np.maximum(luminance, 1e-6))[..., None])
    fade = np.minimum(1.0, luminance / config.color_dark_luminance)
    return np.stack([config.color_lightness_weight * lightness,
                     500.0 * (f[..., 0] - f[..., 1]) * fade,
                     200.0 * (f[..., 1] - f[..., 2]) * fade], axis=-1).astype(np.float32)


def keypoint_pixels(gray: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SIFT interest point locations (rows, cols) inside ``mask``."""
    sift = cv2.SIFT_create()  # type: ignore[attr-defined]
    points = sift.detect(np.clip(gray, 0, 255).astype(np.uint8), mask.astype(np.uint8) * 255)
    if not points:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    uv = np.array([p.pt for p in points])
    cols = np.clip(np.rint(uv[:, 0]), 0, gray.shape[1] - 1).astype(np.intp)
    rows = np.clip(np.rint(uv[:, 1]), 0, gray.shape[0] - 1).astype(np.intp)
    keep = mask[rows, cols]
    return rows[keep], cols[keep]


@dataclass(frozen=True)
class EdgePoints:
    rows: np.ndarray
    cols: np.ndarray


def edge_points(gray: np.ndarray, mask: np.ndarray, step_px: int) -> EdgePoints:
    """Canny edges inside ``mask``, thinned to about one per ``step_px`` pixels."""
    edges = cv2.Canny(np.clip(gray, 0, 255).astype(np.uint8), 50, 120) > 0
    edges &= mask
    rows, cols = np.nonzero(edges)
    if len(rows) == 0:
        return EdgePoints(rows, cols)
    keys = (rows // step_px) * (gray.shape[1] // step_px + 1) + cols // step_px
    _, first = np.unique(keys, return_index=True)
    return EdgePoints(rows[first], cols[first])


def shape_context(rows: np.ndarray, cols: np.ndarray, depth: np.ndarray, fx: float,
                  config: FeatureConfig) -> np.ndarray:
    """Log-polar histograms (N, r*theta) of the other edge points around each edge point
    (Belongie et al.), with the radius scaled by depth so it spans a fixed metric size."""
    n = len(rows)
    dim = config.shape_bins_r * config.shape_bins_theta
    if n == 0:
        return np.zeros((0, dim), np.float32)
    # edge coordinates in metres on the image plane at each point's own depth
    scale = depth / fx
    dy = (rows[None, :] - rows[:, None]) * scale[:, None]
    dx = (cols[None, :] - cols[:, None]) * scale[:, None]
    radius = np.sqrt(dx * dx + dy * dy) / config.shape_radius_m
    theta = (np.arctan2(dy, dx) % (2 * np.pi)) / (2 * np.pi) * config.shape_bins_theta
    # log radial bins from 1/8 to 1 of the radius
    r_edges = np.logspace(np.log10(0.125), 0.0, config.shape_bins_r)
    r_bin = np.searchsorted(r_edges, radius)
    valid = (radius > 0) & (r_bin < config.shape_bins_r)
    t_bin = np.minimum(theta.astype(np.int64), config.shape_bins_theta - 1)
    flat = r_bin * config.shape_bins_theta + t_bin
    owner = np.broadcast_to(np.arange(n)[:, None], flat.shape)
    hist = np.zeros((n, dim), np.float32)
    np.add.at(hist, (owner[valid], flat[valid]), 1.0)
    total = hist.sum(axis=1, keepdims=True)
    return hist / np.maximum(total, 1.0)
