"""Calibrating a library's decision thresholds on labelled scenes
(``python -m brass_recognition.calibrate``): the pooled choice, its place in
``library.json`` and the recognizers that start from it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from brass_recognition import ModelLibrary, ModelLibraryError, Recognizer
from brass_recognition.calibrate import main
from brass_recognition.model import Calibration
from brass_recognition.scenes_objects import OBJECTS_ROOT
from brass_recognition.threshold_selection import (
    DetectionCounts,
    pooled_choice,
    precision_recall_f,
)

from .recognition_fixtures import LABELS
from .test_recognition_errors import tiny_library


def counts(tp: int, fp: int, fn: int) -> DetectionCounts:
    return DetectionCounts(tp, fp, fn)


def test_the_pooled_choice_is_best_over_every_scene_with_ties_in_the_middle():
    # scene 0 alone prefers threshold 0, the pool prefers 2
    sweep = [[counts(3, 0, 0), counts(2, 0, 1), counts(2, 0, 1)],
             [counts(0, 3, 1), counts(1, 1, 0), counts(1, 0, 0)]]
    assert pooled_choice(sweep) == 2
    tied = [[counts(1, 0, 0)] * 5]
    assert pooled_choice(tied) == 2
    assert pooled_choice(tied * 2, (5,)) == 2
    with pytest.raises(ValueError, match="at least 1 scene"):
        pooled_choice([])
    with pytest.raises(ValueError, match="same, non-empty list"):
        pooled_choice([[counts(1, 0, 0)], [counts(1, 0, 0)] * 2])
    with pytest.raises(ValueError, match="grid of shape"):
        pooled_choice([[counts(1, 0, 0)] * 3], (2, 2))


def test_a_calibration_round_trips_and_recognizers_start_from_it(tmp_path):
    library = tiny_library()
    assert library.default_config().ratio_color == 0.6            # the uncalibrated default
    library.calibration = Calibration({"ratio_color": 0.4, "consistency_min_fraction": 0.7},
                                      scenes=12, chosen=counts(30, 1, 2),
                                      default=counts(25, 1, 7))
    library.save(tmp_path)
    again = ModelLibrary.load(tmp_path)
    assert again.calibration == library.calibration
    config = Recognizer(again).config
    assert (config.ratio_color, config.consistency_min_fraction) == (0.4, 0.7)
    assert again.default_config(calibrated=False).ratio_color == 0.6
    assert again.subset(again.labels[:1]).calibration == library.calibration
    stored = json.loads((tmp_path / "library.json").read_text())["calibration"]
    assert stored["chosen"] == {"true_positives": 30, "false_positives": 1,
                                "false_negatives": 2}


@pytest.mark.parametrize("entry, message", [
    ({"settings": {"query_stride_px": 4}, "scenes": 1,
      "chosen": {"true_positives": 1, "false_positives": 0, "false_negatives": 0},
      "default": {"true_positives": 1, "false_positives": 0, "false_negatives": 0}},
     "query_stride_px.*not among the thresholds"),
    ({"settings": {"ratio_color": 0.4}, "scenes": 1}, "chosen"),
    ({"settings": {"ratio_color": "high"}, "scenes": 1, "chosen": {}, "default": {}},
     "high"),
])
def test_a_bad_calibration_entry_names_the_file(tmp_path, entry, message):
    tiny_library().save(tmp_path)
    meta = json.loads((tmp_path / "library.json").read_text())
    meta["calibration"] = entry
    (tmp_path / "library.json").write_text(json.dumps(meta))
    with pytest.raises(ModelLibraryError, match=f"library.json: bad calibration entry.*{message}"):
        ModelLibrary.load(tmp_path)


def test_nothing_declared_has_precision_one():
    assert precision_recall_f(counts(0, 0, 4)) == (1.0, 0.0, 0.0)
    assert precision_recall_f(counts(3, 1, 0)) == (0.75, 1.0, pytest.approx(6 / 7))


def write_scenes(folder: Path, split: str, scenes: int, labels: tuple[str, ...], seed: int,
                 width: int = 640) -> Path:
    from brass_recognition.scenes_dataset import SplitConfig, write_split

    write_split(folder, SplitConfig(split=split, scenes=scenes, width=width, labels=labels,
                                    min_objects=1, max_objects=3, seed=seed), progress=False)
    return folder


@pytest.mark.slow
def test_the_cli_calibrates_on_scenes_and_checks_on_others(library_dir, tmp_path, capsys):
    models = tmp_path / "objects"
    shutil.copytree(library_dir, models)
    scenes = write_scenes(tmp_path / "challenge", "challenge", 2, LABELS, seed=11)
    other = write_scenes(tmp_path / "willow", "willow", 1, LABELS, seed=12)
    before = (models / "library.json").read_text()

    assert main([str(models), str(scenes), "--check", str(other), "--dry-run", "--quiet"]) == 0
    shown = capsys.readouterr().out
    assert "chosen on 2 scenes" in shown and f"on the 1 scenes of {other}" in shown
    assert (models / "library.json").read_text() == before        # a dry run writes nothing

    assert main([str(models), str(scenes), "--quiet"]) == 0
    calibration = ModelLibrary.load(models).calibration
    assert calibration is not None and calibration.scenes == 2
    library = ModelLibrary.load(models)
    swept = library.default_config(calibrated=False)
    assert set(calibration.settings) == {"ratio_color", "consistency_min_fraction",
                                         "explained_min_fraction"}   # the rules' thresholds
    assert swept.blending is False and library.blending is None
    truths = [json.loads(p.read_text()) for p in sorted((scenes / "cases").glob("*/truth.json"))]
    objects = sum(len(t["labels"]) for t in truths)
    for pooled in (calibration.chosen, calibration.default):
        assert pooled.true_positives + pooled.false_negatives <= objects   # found, missed
    assert precision_recall_f(calibration.chosen)[2] >= precision_recall_f(calibration.default)[2]
    config = Recognizer(library).config
    assert {k: getattr(config, k) for k in calibration.settings} == calibration.settings


@pytest.mark.skipif(not (OBJECTS_ROOT / "soap").is_dir(), reason="object scans not present")
def test_the_cli_refuses_scenes_of_other_objects_and_folders_without_cases(tmp_path, capsys):
    models = tmp_path / "objects"
    tiny_library().save(models)
    strangers = write_scenes(tmp_path / "challenge", "challenge", 1, ("soap",), seed=1,
                             width=160)
    assert main([str(models), str(strangers), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "challenge_0000" in err and "['soap'] are not in the model library" in err
    assert main([str(models), str(tmp_path), "--quiet"]) == 2
    assert f"scenes {tmp_path}: no cases/ folder" in capsys.readouterr().err
    assert main([str(tmp_path / "nowhere"), str(strangers)]) == 2
    assert "nowhere: no such model library folder" in capsys.readouterr().err


def test_the_cli_has_help(capsys):
    with pytest.raises(SystemExit) as exited:
        main(["--help"])
    assert exited.value.code == 0
    assert "--check" in capsys.readouterr().out

