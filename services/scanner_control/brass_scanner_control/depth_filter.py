"""Depth discontinuity filtering (Section 4.3.1, after Whelan et al.).

Each pixel gets the value of its k×k patch, ``max(max p - p_mid, p_mid - min p)``: the
largest depth step from the centre to a neighbour. The source writes the second term as
``min p - p_mid``, which is never positive and would ignore the centre lying *behind* its
neighbours; we take its magnitude so both sides of an edge are judged. A pixel is kept when
that value is below the threshold and no pixel of its patch is missing (Figure 4.4 also marks
pixels next to unmeasured ones).

Two presets: the source's 3×3 patch (threshold 1 cm, which a 0.75 m Kinect surface at
grazing angles stays below) and the official YCB tools' 7×7 patch with 0.1 m.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from scipy.ndimage import maximum_filter, minimum_filter

from .errors import ScanInputError


@dataclass(frozen=True)
class DiscontinuityRule:
    patch: int
    threshold_m: float

    def __post_init__(self) -> None:
        if self.patch < 3 or self.patch % 2 == 0:
            raise ScanInputError(f"patch: expected an odd size >= 3, got {self.patch}")
        if not self.threshold_m > 0:
            raise ScanInputError(f"threshold_m: expected > 0, got {self.threshold_m}")


class FilterPreset(str, Enum):
    SOURCE = "source"   # 3x3, Section 4.3.1
    YCB = "ycb"         # 7x7, 0.1 m, as in the YCB distribution's scripts

    @property
    def rule(self) -> DiscontinuityRule:
        return {FilterPreset.SOURCE: DiscontinuityRule(3, 0.01),
                FilterPreset.YCB: DiscontinuityRule(7, 0.1)}[self]


def discontinuity_mask(depth_m: np.ndarray, rule: DiscontinuityRule) -> np.ndarray:
    """True where a depth pixel is reliable; ``depth_m`` in metres with NaN where missing."""
    depth = np.asarray(depth_m, np.float64)
    if depth.ndim != 2:
        raise ScanInputError(f"depth: expected an (H, W) map, got shape {depth.shape}")
    missing = ~np.isfinite(depth)
    hi = maximum_filter(np.where(missing, -np.inf, depth), rule.patch, mode="nearest")
    lo = minimum_filter(np.where(missing, np.inf, depth), rule.patch, mode="nearest")
    near_missing = maximum_filter(missing, rule.patch, mode="constant", cval=True)
    with np.errstate(invalid="ignore"):
        step = np.maximum(hi - depth, depth - lo)
    return ~near_missing & (step < rule.threshold_m)


def filter_depth(depth_m: np.ndarray, rule: DiscontinuityRule) -> np.ndarray:
    """``depth_m`` with unreliable pixels set to NaN."""
    return np.where(discontinuity_mask(depth_m, rule), depth_m, np.nan)
