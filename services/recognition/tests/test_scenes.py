"""The recognition benchmark's synthetic data: training views, test scenes, the benchmark
dataset on disk, its CLI and its metrics. Small images and cheap meshes only."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from brass_recognition.scenes import TrainingView, main, render_training_views
from brass_recognition.scenes_dataset import (
    SplitConfig,
    benchmark_spec,
    choose_objects,
    generate_scene,
    read_cases,
    read_library,
    scene_rng,
    scene_truth,
    write_split,
)
from brass_recognition.scenes_objects import (
    LIBRARY_ORDER,
    OBJECTS_ROOT,
    library_labels,
    load_scan,
)

from brass import PointCloud
from brass_datasets.benchmark import parse_spec
from brass_datasets.recognition_metrics import (
    failed_scene,
    score_outputs,
    score_scene,
    summarize,
)
from brass_datasets.render import Intrinsics, project

pytestmark = pytest.mark.skipif(not (OBJECTS_ROOT / "soap").is_dir(),
                                reason="shared object scans not present")
SMALL = Intrinsics.kinect(160, 120)
CHEAP = ("book_holder_1", "book_holder_2", "plate_holder", "soap")


def small_config(split: str, scenes: int = 3, min_objects: int = 1,
                 seed: int = 0) -> SplitConfig:
    return SplitConfig(split=split, scenes=scenes, width=160, labels=CHEAP,
                       min_objects=min_objects, max_objects=3, seed=seed)


def pixels_of(points: np.ndarray, camera_from_object: np.ndarray,
              k: Intrinsics) -> np.ndarray:
    in_camera = points @ camera_from_object[:3, :3].T + camera_from_object[:3, 3]
    uv = np.rint(project(in_camera, k)).astype(int)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < k.width) & (uv[:, 1] >= 0) & (uv[:, 1] < k.height)
    return uv[inside]


@pytest.mark.slow
def test_training_views_go_once_round_and_their_poses_match_the_pixels() -> None:
    views = render_training_views(OBJECTS_ROOT / "soap", n_views=4, intrinsics=SMALL,
                                  distance=0.5, seed=3)
    assert len(views) == 4 and all(isinstance(v, TrainingView) for v in views)
    model = load_scan("soap").model_points
    for view in views:
        assert view.rgb.shape == (120, 160, 3) and view.points.shape == (120, 160, 3)
        assert view.points.dtype == np.float32 and view.mask.dtype == bool
        assert view.mask.sum() > 100
        uv = pixels_of(model, view.camera_from_object, SMALL)
        assert view.mask[uv[:, 1], uv[:, 0]].mean() > 0.8
        shifted = view.camera_from_object.copy()
        shifted[0, 3] += 0.05
        uv = pixels_of(model, shifted, SMALL)
        assert view.mask[uv[:, 1], uv[:, 0]].mean() < 0.3
        # observed object points lie on the model under the view's pose
        seen = view.points[view.mask & np.isfinite(view.points[..., 2])]
        local = (seen - view.camera_from_object[:3, 3]) @ view.camera_from_object[:3, :3]
        gaps = np.linalg.norm(local[:, None] - model[None], axis=-1).min(axis=1)
        assert np.median(gaps) < 0.01
        assert np.allclose(view.object_from_camera @ view.camera_from_object, np.eye(4))
    # a quarter turn between views about the turntable's vertical axis
    relative = views[1].camera_from_object @ np.linalg.inv(views[0].camera_from_object)
    angle = np.degrees(np.arccos((np.trace(relative[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(90, abs=0.5)
    with pytest.raises(ValueError, match="elevation_deg"):
        render_training_views(OBJECTS_ROOT / "soap", n_views=1, elevation_deg=95)


def test_scene_truth_matches_what_was_rendered() -> None:
    config = small_config("willow", min_objects=3)
    scene = generate_scene(config, 0)
    assert scene.points.shape == (120, 160, 3) and scene.rgb.dtype == np.uint8
    assert np.isclose(np.linalg.norm(scene.gravity), 1.0)
    assert sum(o.imposter for o in scene.objects) >= 1
    for i, obj in enumerate(scene.objects):
        assert 0 <= obj.visible_fraction <= 1
        if obj.visible_fraction > 0.5:
            uv = pixels_of(obj.model_points, obj.camera_from_object, scene.intrinsics)
            assert (scene.instance[uv[:, 1], uv[:, 0]] == i).mean() > 0.4
    # gravity is the world's -z seen from the camera
    down = np.linalg.inv(scene.world_from_camera)[:3, :3] @ [0, 0, -1]
    assert np.allclose(scene.gravity, down)


def test_scenes_are_deterministic_and_objects_do_not_overlap() -> None:
    config = small_config("challenge", min_objects=3)
    first, again = generate_scene(config, 1), generate_scene(config, 1)
    assert np.array_equal(first.rgb, again.rgb)
    assert np.array_equal(first.points, again.points, equal_nan=True)
    assert not any(o.imposter for o in first.objects)
    other = generate_scene(small_config("challenge", min_objects=3, seed=5), 1)
    assert not np.array_equal(first.rgb, other.rgb)
    placed = []
    for obj in first.objects:
        rested = load_scan(obj.label)
        world = first.world_from_camera @ obj.camera_from_object @ np.linalg.inv(
            rested.table_from_object)
        assert abs(world[2, 3]) < 1e-9             # standing on the table z = 0
        placed.append((world[:2, 3], rested.footprint_radius))
    for i, (a, ra) in enumerate(placed):
        for b, rb in placed[i + 1:]:
            assert np.linalg.norm(a - b) >= ra + rb
    truth = scene_truth(config, 1, first)
    assert truth["labels"] == sorted(o.label for o in first.objects)
    assert len(set(truth["labels"])) == len(truth["labels"])


def test_a_split_is_written_as_a_benchmark_dataset(tmp_path: Path) -> None:
    config = small_config("willow", scenes=3)
    assert write_split(tmp_path, config, progress=False) == 3
    spec = parse_spec((tmp_path / "benchmark.json").read_text(), "test")
    assert spec == benchmark_spec(config) and spec.method == "detect_objects"
    assert read_library(tmp_path)["library"] == list(CHEAP)
    cases = read_cases(tmp_path)
    assert [c.case for c in cases] == ["willow_0000", "willow_0001", "willow_0002"]
    for case in cases:
        cloud = case.cloud
        assert isinstance(cloud, PointCloud) and cloud.organized
        assert cloud.shape == (120, 160) and cloud.rgb is not None
        assert cloud.intrinsics is not None and cloud.gravity is not None
        truth = case.truth
        assert set(truth["labels"]) <= set(CHEAP)
        assert set(truth["model_points"]) == set(truth["labels"])
        assert all(o["label"] in truth["labels"] or o["imposter"] for o in truth["objects"])


def test_cli_writes_a_split_and_refuses_bad_settings(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0 and "willow" in capsys.readouterr().out
    assert main(["challenge", str(tmp_path / "bad"), "--library-size", "99", "--quiet"]) == 2
    assert "library size must be 1..35" in capsys.readouterr().err
    assert main(["challenge", str(tmp_path / "ok"), "--scenes", "1", "--width", "160",
                 "--library-size", "3", "--max-objects", "1", "--quiet"]) == 0
    truth = json.loads((tmp_path / "ok/cases/challenge_0000/truth.json").read_text())
    assert truth["object_count"] == 1 and truth["labels"][0] in LIBRARY_ORDER[:3]


def test_library_choice_is_fixed() -> None:
    assert library_labels(5) == list(LIBRARY_ORDER[:5])
    assert len(set(LIBRARY_ORDER)) == 35
    with pytest.raises(ValueError, match="library size"):
        library_labels(0)
    with pytest.raises(ValueError, match="split must be one of"):
        SplitConfig(split="kitchen")


def test_a_library_of_labels_takes_its_real_imposters_from_the_list_given() -> None:
    pool = ("glue_1", "scissors")
    config = replace(small_config("willow"), imposters=pool)
    assert config.imposter_pool == list(pool)
    assert small_config("willow").imposter_pool == []      # procedural imposters only
    real: set[str] = set()
    for index in range(12):
        objects, flags = choose_objects(config, scene_rng(config, index))
        for obj, imposter in zip(objects, flags, strict=True):
            if not imposter:
                assert obj.label in CHEAP
            elif obj.label in LIBRARY_ORDER:
                real.add(obj.label)
    assert real and real <= set(pool)
    with pytest.raises(ValueError, match="must not be library objects, got \\['soap'\\]"):
        replace(config, imposters=("soap", "glue_1"))
    with pytest.raises(ValueError, match="imposters are given with a library of labels"):
        SplitConfig(split="willow", imposters=pool)


def truth_with(objects: list[dict[str, object]]) -> dict[str, object]:
    points = np.random.default_rng(0).uniform(-0.05, 0.05, (64, 3))
    return {"objects": objects, "labels": [o["label"] for o in objects if not o["imposter"]],
            "model_points": {o["label"]: points.tolist() for o in objects}}


def at(x: float) -> list[list[float]]:
    pose = np.eye(4)
    pose[:3, 3] = (x, 0, 1)
    return pose.tolist()


def test_metrics_count_hits_false_alarms_misses_and_pose() -> None:
    truth = truth_with([
        {"label": "a", "imposter": False, "pose": at(0), "visible_fraction": 1.0,
         "diameter": 0.17},
        {"label": "b", "imposter": False, "pose": at(0.3), "visible_fraction": 0.8,
         "diameter": 0.17},
        {"label": "c", "imposter": False, "pose": at(0.6), "visible_fraction": 0.05,
         "diameter": 0.17},
        {"label": "x", "imposter": True, "pose": at(0.9), "visible_fraction": 1.0,
         "diameter": 0.17},
    ])
    # a: right label, pose 5 cm off (> 10% of 0.17 m); c: optional; d: a false alarm
    score = score_scene(["a", "c", "d"], [at(0.05), at(0.6), at(0.9)], truth)
    assert (score.true_positives, score.false_positives, score.false_negatives) == (1, 1, 1)
    assert score.pose_correct == 0 and score.translation_error[0] == pytest.approx(0.05)
    # which: b missed (80 % visible; c under 10 % is optional, not missed), d reported falsely
    assert score.missed == [("b", 0.8)] and score.false_labels == ["d"]
    good = score_scene(["b", "a"], [at(0.3), at(0.001)], truth)
    assert (good.true_positives, good.false_positives, good.pose_correct) == (2, 0, 2)
    assert good.missed == [] and good.false_labels == []
    assert failed_scene(truth).missed == [("a", 1.0), ("b", 0.8)]
    summary = summarize([score, good, failed_scene(truth)])
    assert (summary.true_positives, summary.false_positives, summary.false_negatives) == (
        3, 1, 1 + 0 + 2)
    assert summary.precision == pytest.approx(3 / 4) and summary.recall == pytest.approx(3 / 6)
    assert summary.f_score == pytest.approx(2 * 0.75 * 0.5 / 1.25)
    assert summary.add_s_recall == pytest.approx(2 / 6) and summary.failed == 1
    with pytest.raises(ValueError, match="no 'poses'"):
        score_outputs({"labels": []}, truth)
    assert score_outputs({"labels": [], "poses": []}, truth).false_negatives == 2


def test_bundled_benchmark_datasets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from brass_recognition import scenes_bundled
    from brass_recognition.model import ModelLibrary

    small = scenes_bundled.BundledSettings(scenes=1, width=160, training_views=4,
                                           resolution=4, blending_examples=0,
                                           calibration_scenes=1)
    monkeypatch.setattr(scenes_bundled, "SETTINGS", small)
    monkeypatch.setattr(scenes_bundled, "shipped_scans", lambda: ["plastic_apple"])
    bundled = scenes_bundled.bundled_datasets()
    assert [b.dataset for b in bundled] == [scenes_bundled.MODELS_DATASET,
                                            "brass/instance_recognition_challenge_bench",
                                            "brass/instance_recognition_willow_bench"]
    assert all(b.deferred for b in bundled) and bundled[0].spec is None
    specs = [b.spec() for b in bundled[1:]]
    assert [s.task for s in specs] == ["instance_recognition_challenge",
                                       "instance_recognition_willow"]
    assert all(s.data_mapping == {"candidate_objects": scenes_bundled.MODELS_DATASET}
               for s in specs)
    # Made once: the fingerprint is stable, and changes with what the data is made from.
    prints = [b.fingerprint() for b in bundled]
    assert len(set(prints)) == 3 and prints == [b.fingerprint() for b in bundled]
    monkeypatch.setattr(scenes_bundled, "SETTINGS", replace(small, scenes=2))
    assert [b.fingerprint() for b in bundled][1:] != prints[1:]
    monkeypatch.setattr(scenes_bundled, "SETTINGS", small)
    monkeypatch.setattr(scenes_bundled, "shipped_scans", lambda: ["plastic_apple", "fork"])
    assert bundled[0].fingerprint() != prints[0]
    monkeypatch.setattr(scenes_bundled, "shipped_scans", lambda: ["plastic_apple"])

    bundled[0].write(tmp_path / "models")
    library = ModelLibrary.load(tmp_path / "models/objects")
    assert library.labels == ["plastic_apple"]
    # calibrated on a scene of each split, drawn apart from the benchmark's
    assert library.calibration is not None and library.calibration.scenes == 2
    assert "ratio_color" in library.calibration.settings
    bundled[1].write(tmp_path / "challenge")
    truth = json.loads((tmp_path / "challenge/cases/challenge_0000/truth.json").read_text())
    assert truth["labels"] == ["plastic_apple"]
    assert (tmp_path / "challenge/ATTRIBUTION.txt").is_file()
    assert (tmp_path / "models/ATTRIBUTION.txt").is_file()


def test_pooled_statistics_sum_counts_over_cases() -> None:
    from brass_datasets.recognition_metrics import case_counts, pooled

    truth = truth_with([{"label": "a", "imposter": False, "pose": at(0),
                         "visible_fraction": 1.0, "diameter": 0.2}])
    hit = case_counts({"labels": ["a"], "poses": [at(0)]}, truth)
    alarm = case_counts({"labels": ["a", "z"], "poses": [at(0), at(1)]}, truth)
    failed = case_counts(None, truth)
    assert pooled("precision", [hit, alarm, failed]) == pytest.approx(2 / 3)
    assert pooled("recall", [hit, alarm, failed]) == pytest.approx(2 / 3)
    assert pooled("add_s_recall", [hit, failed]) == pytest.approx(1 / 2)
    with pytest.raises(ValueError, match="unknown recognition statistic"):
        pooled("accuracy", [hit])
