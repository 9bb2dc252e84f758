"""Leave-one-scene-out threshold selection (Section 2.3.2): a scene's threshold is chosen
on the other scenes only, and its own detections cannot move it."""

from __future__ import annotations

import numpy as np
import pytest
from brass_recognition.threshold_selection import (
    DetectionCounts,
    leave_one_scene_out,
    pooled_f_score,
)

# thresholds low, high. Scenes 0 and 1 are perfect at the low threshold and lose an object
# at the high one; scene 2 is flooded with false positives at the low one.
SWEEP = [
    [DetectionCounts(2, 0, 0), DetectionCounts(1, 0, 1)],
    [DetectionCounts(2, 0, 0), DetectionCounts(1, 0, 1)],
    [DetectionCounts(0, 10, 1), DetectionCounts(1, 0, 0)],
]


def best_on(scenes: list[int]) -> int:
    f = [pooled_f_score([SWEEP[i][t] for i in scenes]) for t in range(2)]
    return int(np.argmax(f))


def test_each_scene_gets_the_threshold_best_on_the_other_scenes():
    assert leave_one_scene_out(SWEEP) == [1, 1, 0]


def test_scene_2_would_choose_otherwise_if_its_own_detections_counted():
    # all three scenes together prefer the high threshold; without scene 2 the low one wins
    assert best_on([0, 1, 2]) == 1
    assert best_on([0, 1]) == 0
    assert leave_one_scene_out(SWEEP)[2] == 0


def test_a_scenes_own_counts_never_move_its_threshold():
    rng = np.random.default_rng(0)
    base = leave_one_scene_out(SWEEP)
    for _ in range(50):
        for i in range(len(SWEEP)):
            changed = [list(row) for row in SWEEP]
            changed[i] = [DetectionCounts(*map(int, rng.integers(0, 20, 3))) for _ in range(2)]
            assert leave_one_scene_out(changed)[i] == base[i]


def test_ties_go_to_the_middle_of_the_plateau():
    flat = [[DetectionCounts(1, 0, 0)] * 5, [DetectionCounts(1, 0, 0)] * 5]
    assert leave_one_scene_out(flat) == [2, 2]


def test_ties_in_a_grid_go_to_the_middle_of_the_plateau_along_every_axis():
    # a 2 x 5 grid, flattened with the last axis fastest; the best settings are both rows
    # of columns 1-3. The middle of their flattened indices (1, 2, 3, 6, 7, 8) is 6, the
    # plateau's edge in the second threshold; its centre there is column 2.
    good, bad = DetectionCounts(1, 0, 0), DetectionCounts(0, 0, 1)
    row = [good if column in (1, 2, 3) else bad for _ in range(2) for column in range(5)]
    scenes = [row, row, row]
    assert leave_one_scene_out(scenes) == [6, 6, 6]
    assert leave_one_scene_out(scenes, shape=(2, 5)) == [2, 2, 2]
    with pytest.raises(ValueError, match="shape \\(2, 4\\) has 8 settings.*swept over 10"):
        leave_one_scene_out(scenes, shape=(2, 4))


def test_fewer_than_two_scenes_or_ragged_sweeps_are_refused():
    with pytest.raises(ValueError, match="at least 2 scenes"):
        leave_one_scene_out([SWEEP[0]])
    with pytest.raises(ValueError, match="same, non-empty list"):
        leave_one_scene_out([SWEEP[0], SWEEP[1][:1]])


def test_pooled_f_sums_counts_before_the_ratio():
    # per-scene F would be 1.0 and 0.0 (mean 0.5); pooled: P = 1/2, R = 1/2
    assert pooled_f_score([DetectionCounts(1, 0, 0), DetectionCounts(0, 1, 1)]) == 0.5
