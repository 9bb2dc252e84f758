"""A small trained library shared by the recognition tests: three real scans rendered on
the turntable at 320x240 and trained at full (every-pixel) resolution, and six 640x480
table scenes of them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from .recognition_fixtures import LABELS, OBJECTS


@pytest.fixture(scope="session")
def training_views() -> dict[str, list[Any]]:
    from brass_recognition.scenes import render_training_views

    from brass_datasets.render import Intrinsics

    if not OBJECTS.is_dir():
        pytest.skip(f"the object scans are not at {OBJECTS}")
    return {label: render_training_views(OBJECTS / label, n_views=12,
                                         intrinsics=Intrinsics.kinect(320, 240), distance=0.55)
            for label in LABELS}


@pytest.fixture(scope="session")
def library_dir(training_views: dict[str, list[Any]],
                tmp_path_factory: pytest.TempPathFactory) -> Path:
    from brass_recognition.training import train_library

    out = tmp_path_factory.mktemp("models") / "objects"
    train_library(training_views, out, resolution=1)
    return out


@pytest.fixture(scope="session")
def table_scenes() -> list[Any]:
    from brass_recognition.scenes_layout import compose_scene
    from brass_recognition.scenes_objects import load_scan

    rng = np.random.default_rng(3)
    scenes = []
    for _ in range(6):
        pick = list(rng.choice(LABELS, rng.integers(1, 4), replace=False))
        scenes.append(compose_scene([load_scan(str(label)) for label in pick],
                                    [False] * len(pick), rng, width=640))
    return scenes
