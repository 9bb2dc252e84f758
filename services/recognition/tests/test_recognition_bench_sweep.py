"""The thresholds the recognition bench sweeps for the leave-one-scene-out choice
(``bench/recognition_methods.py``): with blending, the blending threshold and the colour
ratio together, every setting a recognizer of its own."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from brass_recognition import DetectionConfig
from brass_recognition.model import Blending

import brass

from .test_recognition_errors import K, table_cloud, tiny_library

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from recognition_methods import BLEND_COLOUR_RATIOS, RecognizerMethod, ThresholdSweep


def test_a_product_sweep_holds_every_pair_and_the_fixed_one():
    first = ThresholdSweep.around("blend_threshold", (1.0, 3.0), 2.0)
    second = ThresholdSweep.around("ratio_color", (0.0, 0.5), 0.6)
    both = ThresholdSweep.product(first, second)
    assert both.parameters == ("blend_threshold", "ratio_color")
    assert len(both.values) == 9 and both.fixed == (2.0, 0.6) and both.fixed in both.values
    assert both.values[:3] == ((1.0, 0.0), (1.0, 0.5), (1.0, 0.6))   # the last varies fastest
    assert both.settings((3.0, 0.5)) == {"blend_threshold": 3.0, "ratio_color": 0.5}
    assert both.describe(both.fixed) == "2, 0.6"


def test_a_product_of_sweeps_over_one_parameter_is_refused():
    sweep = ThresholdSweep.around("ratio_color", (0.4,), 0.6)
    with pytest.raises(ValueError, match="distinct parameters"):
        ThresholdSweep.product(sweep, sweep)


def test_a_sweep_over_what_the_sweep_remembers_is_refused(monkeypatch):
    # the query stride changes the cluster scores remembered across the sweep
    import recognition_methods

    monkeypatch.setattr(recognition_methods, "recognizer_sweep", lambda library, config:
                        ThresholdSweep.around("query_stride_px", (2, 4), 3))
    with pytest.raises(ValueError, match="query_stride_px"):
        RecognizerMethod("rules", tiny_library(), DetectionConfig(blending=False))


def test_blending_sweeps_its_threshold_and_the_colour_ratio_together():
    library = tiny_library()
    library.blending = Blending({"plain": [1.0] * 5, "metafeatures": [0.0] * 40},
                                {"plain": 2.0, "metafeatures": 1.0})
    method = RecognizerMethod("blending", library, DetectionConfig(metafeatures=False))
    spec = method.sweep_spec
    assert spec.parameters == ("blend_threshold", "ratio_color")
    assert spec.fixed == (2.0, 0.6)
    assert {ratio for _, ratio in spec.values} == {*BLEND_COLOUR_RATIOS, 0.6}
    assert [(r.config.blend_threshold, r.config.ratio_color) for r in method.swept] == list(
        spec.values)
    # an empty table: nothing at the fixed setting nor at any other
    cloud = brass.PointCloud(table_cloud(), rgb=np.zeros((K.height, K.width, 3), np.uint8),
                             intrinsics=K, gravity=[0.0, 0.0, 1.0])
    assert method.detect(cloud) == []
    segments = method.memo["segments"]          # segmented once for the scene...
    for recognizer in method.swept:
        assert recognizer.segment(None) is segments  # type: ignore[arg-type]
    assert method.sweep(cloud) == [[] for _ in spec.values]
    assert method.memo == {}                    # ...and forgotten before the next one
