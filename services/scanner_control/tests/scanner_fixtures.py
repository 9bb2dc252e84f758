"""Helpers the scanner's tests share: the shared scans' folder and small rig
settings. Not a conftest.py: the repository's root conftest owns that module name."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from brass_scanner_control.sim import SimSettings

OBJECTS = Path(os.environ.get("BRASS_OBJECT_SCANS")
               or Path(__file__).resolve().parents[4] / "shared" / "data" / "objects")


def small_settings(**overrides: object) -> SimSettings:
    values: dict[str, object] = {"stops": 4, "canon_scale": 0.06, "carmine_rgb_scale": 0.25,
                                 "depth_scale": 0.5, "cameras": (3, 5), "seed": 3}
    values.update(overrides)
    return SimSettings(**values)  # type: ignore[arg-type]


def scans_or_skip() -> Path:
    """The shared scans' folder, or the test is skipped saying where they were looked for."""
    if not OBJECTS.is_dir():
        pytest.skip(f"the object scans are not at {OBJECTS}")
    return OBJECTS
