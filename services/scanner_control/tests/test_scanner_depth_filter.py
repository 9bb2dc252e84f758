"""Depth discontinuity filtering (Section 4.3.1): the 3x3 rule of the source and the 7x7,
0.1 m rule of the YCB tools."""

from __future__ import annotations

import numpy as np
import pytest
from brass_scanner_control.depth_filter import (
    DiscontinuityRule,
    FilterPreset,
    discontinuity_mask,
    filter_depth,
)
from brass_scanner_control.errors import ScanInputError


def step_scene() -> np.ndarray:
    depth = np.full((20, 30), 1.0)
    depth[:, 15:] = 0.7          # an object edge at column 15, 30 cm in front
    depth[5, 5] = np.nan         # one missing pixel on the background
    return depth


def test_the_source_rule_drops_both_sides_of_an_edge_and_holes():
    keep = discontinuity_mask(step_scene(), FilterPreset.SOURCE.rule)
    assert not keep[:, 14].any() and not keep[:, 15].any()
    assert keep[1:-1, 13].all() and keep[1:-1, 16].all()
    assert not keep[0].any()  # the image border has no full patch
    assert not keep[4:7, 4:7].any() and keep[4:7, 8].all()


def test_the_ycb_rule_uses_a_wider_patch_and_a_larger_threshold():
    rule = FilterPreset.YCB.rule
    assert (rule.patch, rule.threshold_m) == (7, 0.1)
    keep = discontinuity_mask(step_scene(), rule)
    assert not keep[10, 12:18].any() and keep[10, 11] and keep[10, 18]
    gentle = np.full((20, 30), 1.0)
    gentle[:, 15:] = 0.95        # a 5 cm step: below the YCB threshold, above the source's
    assert discontinuity_mask(gentle, rule)[3:-3, 3:-3].all()
    assert not discontinuity_mask(gentle, FilterPreset.SOURCE.rule)[:, 15].any()


def test_a_slanted_plane_survives():
    ramp = 0.8 + 0.002 * np.arange(40)[None, :] * np.ones((30, 1))
    assert discontinuity_mask(ramp, FilterPreset.SOURCE.rule)[1:-1, 1:-1].all()
    np.testing.assert_array_equal(filter_depth(ramp, FilterPreset.SOURCE.rule)[5, 5:10],
                                  ramp[5, 5:10])


def test_bad_rules_and_shapes_are_refused():
    with pytest.raises(ScanInputError, match="odd size"):
        DiscontinuityRule(4, 0.01)
    with pytest.raises(ScanInputError, match="threshold_m"):
        DiscontinuityRule(3, 0.0)
    with pytest.raises(ScanInputError, match=r"\(H, W\)"):
        discontinuity_mask(np.zeros(5), FilterPreset.SOURCE.rule)
