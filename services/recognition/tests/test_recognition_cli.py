"""The training command line: --help, and a one-object library written in the documented
format."""

from __future__ import annotations

import pytest
from brass_recognition.model import ModelLibrary
from brass_recognition.train import main

from .recognition_fixtures import OBJECTS


def test_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    assert "--blending-examples" in capsys.readouterr().out


@pytest.mark.slow
def test_trains_a_library_from_mesh_folders(tmp_path, capsys):
    if not OBJECTS.is_dir():
        pytest.skip(f"the object scans are not at {OBJECTS}")
    assert main([str(tmp_path / "objects"), "soap", "--views", "6", "--resolution", "3",
                 "--blending-examples", "0", "--quiet"]) == 0
    assert "trained 1 objects" in capsys.readouterr().out
    assert ModelLibrary.load(tmp_path / "objects").labels == ["soap"]


def test_an_unknown_object_is_an_error(tmp_path, capsys):
    assert main([str(tmp_path / "objects"), "no_such_object", "--quiet"]) == 2
    assert "no_such_object" in capsys.readouterr().err
