"""The pieces the recognition benches share (``bench/recognition_inputs.py``): training
views, a split read back from disk, the timed training and the seconds per scene."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from brass_recognition import ModelLibrary
from brass_recognition.scenes_dataset import SplitConfig
from brass_recognition.scenes_objects import LIBRARY_ORDER, SHIPPABLE, library_labels

from .recognition_fixtures import LABELS, OBJECTS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from recognition_inputs import (
    SceneSeconds,
    bench_library,
    render_library_views,
    split_cases,
    train_timed,
)


def test_the_bench_libraries_and_their_real_imposters() -> None:
    assert bench_library("scans", None) == (list(LIBRARY_ORDER), ())
    assert bench_library("scans", 5) == (library_labels(5), ())
    labels, imposters = bench_library("ycb", None)
    assert labels == list(SHIPPABLE) and len(labels) == 15
    assert len(imposters) == 20 and not set(imposters) & set(labels)
    assert set(imposters) | set(labels) == set(LIBRARY_ORDER)
    labels, imposters = bench_library("ycb", 3)
    assert labels == list(SHIPPABLE[:3]) and SHIPPABLE[3] in imposters
    with pytest.raises(ValueError, match="library size must be 1..15 for the YCB-derived"):
        bench_library("ycb", 16)
    with pytest.raises(ValueError, match="library must be one of"):
        bench_library("kitchen", None)


def test_scene_seconds_are_the_mean_median_and_90th_percentile() -> None:
    seconds = SceneSeconds.of([float(s) for s in range(1, 11)])
    assert seconds == SceneSeconds(mean=5.5, median=5.5, p90=pytest.approx(9.1), scenes=10)
    assert SceneSeconds.of([3.0]) == SceneSeconds(3.0, 3.0, 3.0, 1)


def test_one_stalled_scene_moves_the_mean_not_the_median() -> None:
    seconds = SceneSeconds.of([0.5] * 9 + [40.0])
    assert seconds.median == 0.5
    assert seconds.mean == pytest.approx(4.45)


def test_no_scene_seconds_is_an_error_not_a_zero() -> None:
    with pytest.raises(ValueError, match="no scene was timed"):
        SceneSeconds.of([])


@pytest.mark.slow
def test_library_views_are_rendered_per_label_at_the_width_asked() -> None:
    if not OBJECTS.is_dir():
        pytest.skip(f"the object scans are not at {OBJECTS}")
    views = render_library_views(LABELS[:2], n_views=2, width=64, seed=0, progress=False)
    assert list(views) == list(LABELS[:2])
    for label_views in views.values():
        assert len(label_views) == 2
        assert label_views[0].rgb.shape == (48, 64, 3)
        assert label_views[0].mask.any()


@pytest.mark.slow
def test_a_split_is_read_back_with_objects_of_its_library_only(tmp_path: Path) -> None:
    if not OBJECTS.is_dir():
        pytest.skip(f"the object scans are not at {OBJECTS}")
    config = SplitConfig(split="challenge", scenes=2, library_size=3, width=64)
    cases = split_cases(tmp_path / "split", config, progress=False)
    assert [c.case for c in cases] == ["challenge_0000", "challenge_0001"]
    for case in cases:
        assert case.cloud.xyz.shape == (48, 64, 3)
        assert set(case.truth["labels"]) <= set(library_labels(3))
        assert case.truth["labels"]


@pytest.mark.slow
def test_timed_training_saves_the_library_and_times_each_object(
        training_views: dict[str, list[Any]], tmp_path: Path) -> None:
    label = LABELS[0]
    trained = train_timed({label: training_views[label]}, tmp_path / "models", resolution=4,
                          blending_examples=0, progress=False)
    assert list(trained.per_object) == [label]
    assert trained.per_object[label].steps["Mesh construction"] > 0
    assert 0 < trained.objects_s <= trained.total_s
    assert trained.objects_s == pytest.approx(sum(trained.per_object[label].steps.values()))
    assert ModelLibrary.load(tmp_path / "models").labels == trained.library.labels == [label]
    assert np.isfinite(trained.total_s)
