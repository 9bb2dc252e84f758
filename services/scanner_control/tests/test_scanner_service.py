"""brass/scanner_control through a real embedded platform: calibrate, scan an object into a
writable dataset in the BigBIRD layout, build its model, and the errors a caller sees."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from brass_scanner_control.layout import ObjectReader
from brass_scanner_control.service import ScannerControl
from brass_scanner_control.store import LocalFolder
from scanner_fixtures import scans_or_skip

import brass
from brass._dataset_transfer import DatasetTransfer

REF = "test/scanner_control"
RIG = {"seed": 5, "canon_scale": 0.15, "carmine_rgb_scale": 0.5, "depth_scale": 1.0,
       "cameras": [5]}


def push(platform: Any, folder: Path, name: str) -> str:
    DatasetTransfer(platform.client(), progress=False).push(folder, name)
    return name


@pytest.mark.slow
def test_calibrate_scan_and_build_a_model_through_the_platform(platform, tmp_path):
    objects_dir = scans_or_skip()
    platform.load(ScannerControl, REF)
    meshes = tmp_path / "meshes"
    shutil.copytree(objects_dir / "plastic_orange", meshes / "plastic_orange")
    empty = tmp_path / "empty"
    empty.mkdir()
    mapping = {"scans": push(platform, empty, "scanlab/scans"),
               "objects": push(platform, meshes, "lab/meshes")}
    scanner = platform.connect(f"brass://{REF}", data_mapping=mapping, timeout_s=600)

    report = scanner.calibrate(4, RIG)
    assert set(report["cameras"]) == {"N5", "NP5", "NP5_ir"}
    assert all(c["rms_joint_px"] < 1.0 for c in report["cameras"].values())

    timing = scanner.scan_object("plastic_orange", 4, RIG)
    assert timing["total_s"] == pytest.approx(timing["critical_path_s"], rel=0.05)
    assert timing["total_s"] < timing["serial_sum_s"]

    model = scanner.build_model("plastic_orange", "ycb")
    assert model["views"] == 4 and model["triangles"] > 100
    assert "Poisson reconstruction" in model["stages_s"]

    pulled = tmp_path / "pulled"
    DatasetTransfer(platform.client(), progress=False).pull("scanlab/scans", pulled)
    reader = ObjectReader(LocalFolder(pulled / "plastic_orange"))
    assert reader.angles() == [0, 90, 180, 270]
    assert reader.mask("N5", 90).any()
    assert reader.calibration().depth["NP5"].depth_K.shape == (3, 3)
    assert (pulled / "calibration.h5").is_file()
    assert (pulled / "plastic_orange" / "meshes" / "poisson.ply").is_file()

    with pytest.raises(brass.Conflict, match="never overwritten"):
        scanner.scan_object("plastic_orange", 4, RIG)
    with pytest.raises(brass.ValidationError, match="inside the dataset"):
        scanner.build_model("../elsewhere", "source")
    with pytest.raises(brass.NotFound, match="no scan at 'apple'"):
        scanner.build_model("apple", "source")
    with pytest.raises(brass.ValidationError, match="'depth_filter'"):
        scanner.build_model("plastic_orange", "9x9")
    with pytest.raises(brass.ValidationError, match="input 'rig'"):
        scanner.scan_object("other", 4, {"lasers": 3})
    assert np.isfinite(timing["steps"][0]["measured_s"])
