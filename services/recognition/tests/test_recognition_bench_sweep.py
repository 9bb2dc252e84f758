"""The thresholds the recognition bench sweeps for the leave-one-scene-out choice
(``bench/recognition_methods.py``): with blending, the blending threshold and the colour
ratio together, every setting a recognizer of its own."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from brass_recognition import DetectionConfig
from brass_recognition.model import Blending
from brass_recognition.sweep import (
    BLEND_COLOUR_RATIOS,
    CONSISTENCY_FRACTIONS,
    EXPLAINED_FRACTIONS,
    ThresholdSweep,
)

import brass

from .test_recognition_errors import K, table_cloud, tiny_library

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from recognition_methods import RecognizerMethod


def test_a_product_sweep_holds_every_pair_and_the_fixed_one():
    first = ThresholdSweep.around("blend_threshold", (1.0, 3.0), 2.0)
    second = ThresholdSweep.around("ratio_color", (0.0, 0.5), 0.6)
    both = ThresholdSweep.product(first, second)
    assert both.parameters == ("blend_threshold", "ratio_color")
    assert len(both.values) == 9 and both.fixed == (2.0, 0.6) and both.fixed in both.values
    assert both.values[:3] == ((1.0, 0.0), (1.0, 0.5), (1.0, 0.6))   # the last varies fastest
    assert both.settings((3.0, 0.5)) == {"blend_threshold": 3.0, "ratio_color": 0.5}
    assert both.describe(both.fixed) == "2, 0.6"
    assert both.shape == (3, 3) and first.shape == (3,)


def test_a_sweep_missing_a_combination_of_its_values_is_refused():
    with pytest.raises(ValueError, match="every combination of its values \\(2 x 2\\), got 3"):
        ThresholdSweep(("blend_threshold", "ratio_color"), ((0.0, 0.4), (0.0, 0.5), (1.0, 0.4)),
                       (0.0, 0.4))


def test_a_runs_leave_one_scene_out_choice_takes_the_middle_along_every_threshold():
    from recognition_runs import MethodRun

    from brass_datasets.recognition_metrics import SceneScore

    sweep = ThresholdSweep.product(ThresholdSweep.around("blend_threshold", (0.0,), 1.0),
                                   ThresholdSweep.around("ratio_color", (0.0, 0.2, 0.4, 0.6),
                                                         0.8))
    good, bad = SceneScore(true_positives=1), SceneScore(false_negatives=1)
    row = [good if ratio in (0.2, 0.4, 0.6) else bad for _, ratio in sweep.values]
    run = MethodRun("rules", "challenge", sweep, swept=[row, row, row])
    # the flattened middle of the plateau would be (1.0, 0.2), an edge of the colour ratio's
    assert run.loso_values == [(0.0, 0.4)] * 3


def test_a_run_lists_what_its_leave_one_scene_out_choice_gets_wrong():
    from recognition_report import mistakes_listing
    from recognition_runs import MethodRun

    from brass_datasets.recognition_metrics import SceneScore

    sweep = ThresholdSweep.around("ratio_color", (0.2,), 0.6)
    right, none = SceneScore(true_positives=2), SceneScore(false_negatives=2)
    missed = SceneScore(true_positives=1, false_negatives=1, missed=[("scissors", 0.2)])
    extra = SceneScore(true_positives=2, false_positives=1, false_labels=["black_marker"])
    # every scene's others find more at 0.2, so each scene is scored there
    run = MethodRun("all", "willow", sweep, cases=["s0", "s1", "s2"],
                    swept=[[right, none], [missed, none], [extra, none]])
    assert run.loso_values == [(0.2,)] * 3
    assert [case for case, _ in run.loso_mistakes] == ["s1", "s2"]
    assert mistakes_listing(run).splitlines() == [
        "What all gets wrong on the willow split, leave-one-scene-out",
        "  s1: missed scissors (20% visible)",
        "  s2: reported but not there black_marker"]
    clean = MethodRun("all", "willow", sweep, cases=["s0", "s1"], swept=[[right, none]] * 2)
    assert mistakes_listing(clean).endswith(": nothing")
    single = MethodRun("all", "willow", sweep, cases=["s0"], swept=[[right, none]])
    assert "fewer than 2 scenes" in mistakes_listing(single)


def test_a_product_of_sweeps_over_one_parameter_is_refused():
    sweep = ThresholdSweep.around("ratio_color", (0.4,), 0.6)
    with pytest.raises(ValueError, match="distinct parameters"):
        ThresholdSweep.product(sweep, sweep)


def test_a_sweep_over_what_the_sweep_remembers_is_refused(monkeypatch):
    # the query stride changes the cluster scores remembered across the sweep
    import brass_recognition.sweep

    monkeypatch.setattr(brass_recognition.sweep, "recognizer_sweep", lambda library, config:
                        ThresholdSweep.around("query_stride_px", (2, 4), 3))
    with pytest.raises(ValueError, match="query_stride_px"):
        RecognizerMethod("rules", tiny_library(), DetectionConfig(blending=False))


def test_the_rules_sweep_the_colour_ratio_with_the_consistency_shares():
    spec = RecognizerMethod("rules", tiny_library(), DetectionConfig(blending=False)).sweep_spec
    assert spec.parameters == ("ratio_color", "consistency_min_fraction",
                               "explained_min_fraction")
    assert spec.fixed == (0.6, 0.5, 0.9) and spec.fixed in spec.values
    unchecked = RecognizerMethod("rules", tiny_library(), DetectionConfig(
        blending=False, scene_consistency=False)).sweep_spec
    assert unchecked.parameters == ("ratio_color",)       # the shares would be read by nothing
    assert unchecked.fixed == (0.6,) and (0.6,) in unchecked.values
    without = RecognizerMethod("nn", tiny_library(),
                               DetectionConfig(blending=False, verification=False)).sweep_spec
    assert without.parameters == ("ratio_nn",)


def test_blending_sweeps_its_threshold_and_the_colour_ratio_together():
    library = tiny_library()
    library.blending = Blending({"plain": [1.0] * 5, "metafeatures": [0.0] * 40},
                                {"plain": 2.0, "metafeatures": 1.0})
    method = RecognizerMethod("blending", library, DetectionConfig(metafeatures=False))
    spec = method.sweep_spec
    assert spec.parameters == ("blend_threshold", "ratio_color", "consistency_min_fraction",
                               "explained_min_fraction")
    assert spec.fixed == (2.0, 0.6, 0.5, 0.9)
    assert {v[1] for v in spec.values} == {*BLEND_COLOUR_RATIOS, 0.6}
    assert {v[2] for v in spec.values} == set(CONSISTENCY_FRACTIONS)
    assert {v[3] for v in spec.values} == set(EXPLAINED_FRACTIONS)
    shape = (8, len(BLEND_COLOUR_RATIOS), len(CONSISTENCY_FRACTIONS), len(EXPLAINED_FRACTIONS))
    assert spec.shape == shape and len(spec.values) == int(np.prod(shape))
    assert [(r.config.blend_threshold, r.config.ratio_color, r.config.consistency_min_fraction,
             r.config.explained_min_fraction) for r in method.swept] == list(spec.values)
    # an empty table: nothing at the fixed setting nor at any other
    cloud = brass.PointCloud(table_cloud(), rgb=np.zeros((K.height, K.width, 3), np.uint8),
                             intrinsics=K, gravity=[0.0, 0.0, 1.0])
    assert method.detect(cloud) == []
    segments = method.memo["segments"]          # segmented once for the scene...
    for recognizer in method.swept:
        assert recognizer.segment(None) is segments  # type: ignore[arg-type]
    assert method.sweep(cloud) == [[] for _ in spec.values]
    assert method.memo == {}                    # ...and forgotten before the next one


def calls_of(monkeypatch: pytest.MonkeyPatch, name: str) -> list[tuple[object, ...]]:
    """The arguments of every call of ``Recognizer.<name>`` from now on."""
    from brass_recognition.recognizer import Recognizer

    calls: list[tuple[object, ...]] = []
    original = getattr(Recognizer, name)

    def counted(self, *args):  # type: ignore[no-untyped-def]
        calls.append(args)
        return original(self, *args)

    monkeypatch.setattr(Recognizer, name, counted)
    return calls


def rules_on_one_cluster(depth: float) -> tuple[RecognizerMethod, Any, np.ndarray,
                                                np.ndarray]:
    """A rules method over the empty table scene, a 10 × 10 px cluster and a pose ``depth``
    metres in front of the camera."""
    from .test_recognition_errors import black_table_scene

    method = RecognizerMethod("rules", tiny_library(), DetectionConfig(blending=False))
    mask = np.zeros((K.height, K.width), bool)
    mask[10:20, 10:20] = True
    pose = np.eye(4)
    pose[2, 3] = depth
    return method, black_table_scene(0.6), mask, pose


def test_a_refined_pose_is_remembered_across_the_sweep(monkeypatch):
    refined = calls_of(monkeypatch, "refine_pose")
    method, scene, mask, pose = rules_on_one_cluster(0.57)
    first = method.fixed.refine_pose(scene, 0, pose, mask)
    assert method.swept[0].refine_pose(scene, 0, pose.copy(), mask) is first
    assert len(refined) == 1                     # once for the whole sweep
    other = mask.copy()
    other[0, 0] = True                           # another cluster: refined again
    method.swept[1].refine_pose(scene, 0, pose, other)
    assert len(refined) == 2


def test_the_support_of_a_pose_is_remembered_across_the_sweep(monkeypatch):
    calls = calls_of(monkeypatch, "supported")
    method, scene, _, pose = rules_on_one_cluster(0.57)
    first = method.fixed.supported(scene, 0, pose)
    assert method.swept[0].supported(scene, 0, pose.copy()) == first
    assert len(calls) == 1                       # once for the whole sweep
    moved = pose.copy()
    moved[0, 3] = 0.01                           # another pose: weighed again
    method.swept[1].supported(scene, 0, moved)
    assert len(calls) == 2


def test_the_share_of_a_cluster_a_pose_explains_is_remembered_across_the_sweep(monkeypatch):
    calls = calls_of(monkeypatch, "explained")
    method, scene, mask, pose = rules_on_one_cluster(0.57)
    first = method.fixed.explained(scene, 0, pose, mask)
    assert method.swept[0].explained(scene, 0, pose.copy(), mask.copy()) == first
    assert len(calls) == 1                       # once for the whole sweep
    other = mask.copy()
    other[0, 0] = True                           # another cluster: weighed again
    method.swept[1].explained(scene, 0, pose, other)
    assert len(calls) == 2


def test_the_unexplained_pixels_of_a_set_of_objects_are_remembered_across_the_sweep(
        monkeypatch):
    from brass_recognition.recognizer import _Hypothesis

    calls = calls_of(monkeypatch, "unexplained")
    method, scene, mask, pose = rules_on_one_cluster(0.6)
    accepted = [_Hypothesis(0, pose, 1.0, 1.0, mask)]
    first = method.fixed.unexplained(scene, accepted, 20)
    again = [_Hypothesis(0, pose.copy(), 2.0, 3.0, mask.copy())]   # same object, pose, pixels
    assert method.swept[0].unexplained(scene, again, 20) is first
    assert len(calls) == 1
    moved = pose.copy()
    moved[0, 3] = 0.01
    method.swept[1].unexplained(scene, [_Hypothesis(0, moved, 1.0, 1.0, mask)], 20)
    assert len(calls) == 2
