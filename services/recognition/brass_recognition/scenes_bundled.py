"""The recognition benchmark ``brass up`` registers (``brass_datasets.bundled`` reads
``bundled_datasets()`` from this module), made from the YCB scans that ship with
``brass_datasets`` (``brass_datasets.data.SCANS``, CC BY 4.0):

- ``brass/instance_recognition_ycb_models``: a model library (FORMAT.md) of the fifteen
  scans, trained on turntable renders of them and calibrated (``calibrate``) on scenes of
  both kinds drawn with a seed of their own, never the benchmark's;
- ``brass/instance_recognition_{challenge,willow}_bench``: small Challenge-like and
  Willow-like splits of tabletop scenes of those objects (the Willow-like ones with
  procedural imposters), whose spec maps ``candidate_objects`` to the library above.

Training and rendering take minutes, so these are *deferred*: ``brass up`` makes them in a
background process once the platform serves. Each has a fingerprint of its settings, the
scans, and the code that makes it; a ``brass up`` whose datasets were made from the same
fingerprint makes nothing.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import asdict, dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Any

from brass_datasets.benchmark import BenchmarkSpec
from brass_datasets.data import SCANS, shipped_scans

from .scenes_dataset import SplitConfig, benchmark_spec, write_split

MODELS_DATASET = "brass/instance_recognition_ycb_models"
SPLITS = ("challenge", "willow")
ATTRIBUTION = ("Rendered from YCB Object and Model Set scans (B. Calli et al.), CC BY 4.0, "
               "via the pybullet-URDF-models repository (MIT).")


@dataclass(frozen=True)
class BundledSettings:
    """How big the bundled benchmark is: small enough to prepare in a few minutes on a
    laptop, large enough that every shipped object appears in several scenes."""

    scenes: int = 12
    width: int = 640
    max_objects: int = 6
    training_views: int = 36
    resolution: int = 2
    blending_examples: int = 200
    calibration_scenes: int = 8       # per split, to choose the library's thresholds on


SETTINGS = BundledSettings()


def bundled_config(split: str, settings: BundledSettings | None = None) -> SplitConfig:
    settings = settings or SETTINGS
    return SplitConfig(split=split, scenes=settings.scenes, seed=0, width=settings.width,
                       labels=tuple(shipped_scans()), max_objects=settings.max_objects,
                       objects_root=SCANS, models_dataset=MODELS_DATASET)


def dataset_name(split: str) -> str:
    return f"brass/instance_recognition_{split}_bench"


def _tree_digest(root: Path, pattern: str) -> str:
    digest = hashlib.sha256()
    for path in sorted(root.rglob(pattern)):
        if path.is_file():
            digest.update(str(path.relative_to(root)).encode() + b"\0")
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


@functools.lru_cache(maxsize=1)
def _sources_digest() -> str:
    """The scans, and the code that renders and trains (this package and the renderer)."""
    import brass_datasets.render as render

    code = Path(__file__).resolve().parent
    return hashlib.sha256("".join([
        _tree_digest(SCANS, "*"), _tree_digest(code, "*.py"),
        hashlib.sha256(Path(render.__file__).read_bytes()).hexdigest()]).encode()).hexdigest()


def fingerprint(kind: str, settings: BundledSettings | None = None) -> str:
    """What the bundled ``kind`` (``models`` or a split) is made from, as a short digest."""
    chosen = asdict(settings or SETTINGS)
    chosen["labels"] = shipped_scans()
    text = json.dumps({"kind": kind, "settings": chosen, "sources": _sources_digest(),
                       "version": metadata.version("brass-recognition")}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def write_models(root: Path, settings: BundledSettings | None = None) -> None:
    """The model library of the shipped scans, as ``root/objects``."""
    from .scenes import render_training_views
    from .training import train_library

    settings = settings or SETTINGS
    views = {label: render_training_views(SCANS / label, settings.training_views)
             for label in shipped_scans()}
    library = train_library(views, root / "objects", resolution=settings.resolution,
                            blending_examples=settings.blending_examples)
    if settings.calibration_scenes:
        _calibrate(library, root / "objects", settings)
    (root / "ATTRIBUTION.txt").write_text(ATTRIBUTION + "\n")


def _calibrate(library: Any, folder: Path, settings: BundledSettings) -> None:
    """Choose the library's thresholds on scenes like the benchmark's but not its own."""
    from .calibrate import CALIBRATION_SEED, calibrate_on_rendered
    from .storage import write_library_json

    library.calibration = calibrate_on_rendered(library, [
        replace(bundled_config(split, settings), scenes=settings.calibration_scenes,
                seed=CALIBRATION_SEED) for split in SPLITS])
    write_library_json(library, folder)


def write_bundled(root: Path, split: str, settings: BundledSettings | None = None) -> None:
    """The bundled ``split`` under ``root``."""
    write_split(root, bundled_config(split, settings), progress=False)
    (root / "ATTRIBUTION.txt").write_text(ATTRIBUTION + "\n")


def bundled_datasets() -> list[Any]:
    """The library first, so that a split's mapping resolves once the split is there."""
    from brass_datasets.bundled import BundledDataset

    if not shipped_scans():
        return []
    found = [BundledDataset(MODELS_DATASET, write_models, deferred=True,
                            fingerprint=functools.partial(fingerprint, "models"))]
    found += [BundledDataset(dataset_name(split), functools.partial(write_bundled, split=split),
                             functools.partial(_spec, split), deferred=True,
                             fingerprint=functools.partial(fingerprint, split))
              for split in SPLITS]
    return found


def _spec(split: str) -> BenchmarkSpec:
    return benchmark_spec(bundled_config(split))
