"""The package's public names, and that calibration and model code never import the
simulator (they see only files)."""

from __future__ import annotations

import subprocess
import sys

import brass_scanner_control


def test_all_is_sorted_and_importable():
    assert brass_scanner_control.__all__ == sorted(brass_scanner_control.__all__)
    for name in brass_scanner_control.__all__:
        assert hasattr(brass_scanner_control, name), name


def test_calibration_and_model_do_not_import_the_simulator():
    code = ("import sys, brass_scanner_control.calibration, brass_scanner_control.model; "
            "print(any(m.startswith('brass_scanner_control.sim') for m in sys.modules), "
            "'brass_datasets.render' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.split()
    assert out == ["False", "False"]
