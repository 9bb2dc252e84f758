"""The training command line: --help, and a one-object library written in the documented
format, calibrated on scenes rendered from the same mesh."""

from __future__ import annotations

import pytest
from brass_recognition.model import ModelLibrary
from brass_recognition.train import main

from .recognition_fixtures import OBJECTS


def test_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    shown = capsys.readouterr().out
    assert "--blending-examples" in shown and "--calibration-scenes" in shown


@pytest.mark.slow
def test_trains_a_library_from_mesh_folders(tmp_path, capsys):
    if not OBJECTS.is_dir():
        pytest.skip(f"the object scans are not at {OBJECTS}")
    assert main([str(tmp_path / "objects"), "soap", "--views", "6", "--resolution", "3",
                 "--blending-examples", "0", "--calibration-scenes", "1", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "trained 1 objects" in out and "chosen on 2 scenes" in out
    library = ModelLibrary.load(tmp_path / "objects")
    assert library.labels == ["soap"]
    assert library.calibration is not None and library.calibration.scenes == 2


def test_a_negative_number_of_calibration_scenes_is_an_error(tmp_path, capsys):
    assert main([str(tmp_path / "objects"), "soap", "--calibration-scenes", "-1"]) == 2
    assert "--calibration-scenes must be 0 or more, got -1" in capsys.readouterr().err


def test_an_unknown_object_is_an_error(tmp_path, capsys):
    assert main([str(tmp_path / "objects"), "no_such_object", "--quiet"]) == 2
    assert "no_such_object" in capsys.readouterr().err
