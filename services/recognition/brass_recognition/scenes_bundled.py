"""The recognition benchmark datasets ``brass up`` registers (``brass_datasets.bundled``
reads ``bundled_datasets()`` from this module): small Challenge-like and Willow-like splits
whose library is the YCB-derived scans only (``scenes_objects.SHIPPABLE``, CC BY 4.0), the
only scans whose renders may ship.

Scenes are rendered from the scans in ``shared/data/objects/`` the first time and kept in
the Brass cache, so later ``brass up`` runs copy them; without the scans nothing is bundled.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from brass._config import BrassHome
from brass_datasets.benchmark import BenchmarkSpec

from .scenes_dataset import SplitConfig, benchmark_spec, write_split
from .scenes_objects import OBJECTS_ROOT, SHIPPABLE

BUNDLED_SCENES = 8
BUNDLED_WIDTH = 320
ATTRIBUTION = ("Rendered from YCB Object and Model Set scans (B. Calli et al.), CC BY 4.0, "
               "via the pybullet-URDF-models repository (MIT).")


def bundled_config(split: str) -> SplitConfig:
    return SplitConfig(split=split, scenes=BUNDLED_SCENES, seed=0, width=BUNDLED_WIDTH,
                       labels=SHIPPABLE, max_objects=6)


def dataset_name(split: str) -> str:
    return f"brass/instance_recognition_{split}_bench"


def _cache_key(config: SplitConfig) -> str:
    settings = {k: str(v) for k, v in asdict(config).items()}
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]


def write_bundled(root: Path, split: str) -> None:
    """The bundled ``split`` under ``root``, from the cache when it was rendered before."""
    config = bundled_config(split)
    cached = BrassHome.from_env().cache / "recognition_bench" / _cache_key(config)
    if not (cached / "complete").is_file():
        cached.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=cached.parent) as tmp:
            write_split(Path(tmp), config, progress=False)
            (Path(tmp) / "ATTRIBUTION.txt").write_text(ATTRIBUTION + "\n")
            (Path(tmp) / "complete").write_text("")
            shutil.rmtree(cached, ignore_errors=True)
            shutil.copytree(tmp, cached)
    shutil.copytree(cached, root, dirs_exist_ok=True, ignore=shutil.ignore_patterns("complete"))


def bundled_datasets() -> list[Any]:
    from brass_datasets.bundled import BundledDataset

    if not all((OBJECTS_ROOT / label).is_dir() for label in SHIPPABLE):
        return []
    return [BundledDataset(dataset_name(split), functools.partial(write_bundled, split=split),
                           functools.partial(_spec, split))
            for split in ("challenge", "willow")]


def _spec(split: str) -> BenchmarkSpec:
    return benchmark_spec(bundled_config(split))
