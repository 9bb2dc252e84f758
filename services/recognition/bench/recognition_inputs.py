"""What the recognition benches start from: the settings they share, the library's training
views on the turntable, a split written as a benchmark dataset and read back, the library
trained with each step timed per object, and a run's seconds per scene."""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from brass_recognition import ModelLibrary, Timings, train_library
from brass_recognition.scenes import TrainingView, render_training_views
from brass_recognition.scenes_dataset import Case, SplitConfig, read_cases, write_split
from brass_recognition.scenes_objects import (
    LIBRARY_ORDER,
    OBJECTS_ROOT,
    SHIPPABLE,
    library_labels,
)
from tqdm import tqdm

from brass_datasets.render import Intrinsics

LIBRARIES = ("scans", "ycb")


def require_plotting() -> None:
    """The benches end with PNG plots: say so before the half hour of work, not after."""
    if importlib.util.find_spec("matplotlib") is None:
        raise SystemExit("the recognition benches plot with matplotlib, which is not "
                         "installed: pip install -e 'services/recognition[bench]' (make "
                         "install does)")


def bench_library(library: str, size: int | None) -> tuple[list[str], tuple[str, ...]]:
    """The labels of ``library`` (its first ``size``) and, for the YCB-derived one, the
    real scans its Willow-like split may use as imposters (the scans library's imposters are
    the scans after it in LIBRARY_ORDER, chosen by the split itself)."""
    if library == "scans":
        return library_labels(len(LIBRARY_ORDER) if size is None else size), ()
    if library != "ycb":
        raise ValueError(f"library must be one of {LIBRARIES}, got {library!r}")
    if size is not None and not 1 <= size <= len(SHIPPABLE):
        raise ValueError(f"library size must be 1..{len(SHIPPABLE)} for the YCB-derived "
                         f"library, got {size}")
    labels = list(SHIPPABLE[:size])
    return labels, tuple(label for label in LIBRARY_ORDER if label not in labels)


def add_training_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every recognition bench renders and trains its library with."""
    parser.add_argument("--width", type=int, default=640, help="image width, 4:3 (640)")
    parser.add_argument("--views", type=int, default=36, help="training views per object (36)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resolution", type=int, default=1,
                        help="the recognizer's training resolution (pixel stride)")
    parser.add_argument("--blending-examples", type=int, default=2000,
                        help="simulated occlusions for the recognizer's blending SVM")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def render_library_views(labels: Sequence[str], n_views: int, width: int, seed: int,
                         progress: bool) -> dict[str, list[TrainingView]]:
    """``n_views`` turntable views of each object, at ``width`` × ``width``·3/4."""
    k = Intrinsics.kinect(width, width * 3 // 4)
    return {label: render_training_views(OBJECTS_ROOT / label, n_views=n_views,
                                         intrinsics=k, seed=seed)
            for label in tqdm(labels, desc="training views", unit="object",
                              disable=not progress, file=sys.stderr)}


def split_cases(root: Path, config: SplitConfig, progress: bool) -> list[Case]:
    """The split written under ``root`` as a benchmark dataset, then read back from disk (so
    every method sees what any benchmark client would)."""
    write_split(root, config, progress=progress)
    return read_cases(root)


@dataclass
class TrainedLibrary:
    """A library and how long it took: each object's steps (Table 2.8) and the whole
    training in seconds, blending weights and saving included."""

    library: ModelLibrary
    per_object: dict[str, Timings]
    total_s: float

    @property
    def objects_s(self) -> float:
        """Seconds spent on the objects' own models; the rest of ``total_s`` is the
        blending weights and saving."""
        return sum(sum(t.steps.values()) for t in self.per_object.values())


def train_timed(views: Mapping[str, Sequence[TrainingView]], models_dir: Path | None, *,
                resolution: int, blending_examples: int, progress: bool) -> TrainedLibrary:
    """``train_library`` on ``views`` (saved to ``models_dir`` when given), timed."""
    per_object: dict[str, Timings] = {}
    stages = len(views) + (1 if blending_examples else 0)
    with tqdm(total=stages, desc="training", unit="stage", disable=not progress,
              file=sys.stderr) as bar:
        def advance(fraction: float, message: str) -> None:
            bar.update(round(fraction * stages) - bar.n)
            bar.set_postfix_str(message)

        start = time.perf_counter()
        library = train_library(views, models_dir, resolution=resolution,
                                blending_examples=blending_examples, timings=per_object,
                                progress=advance)
        total = time.perf_counter() - start
    return TrainedLibrary(library, per_object, total)


@dataclass(frozen=True)
class SceneSeconds:
    """Seconds per scene: the mean, the median and the 90th percentile."""

    mean: float
    median: float
    p90: float
    scenes: int

    @classmethod
    def of(cls, seconds: Sequence[float]) -> SceneSeconds:
        if not seconds:
            raise ValueError("no scene was timed: need at least one scene's seconds")
        return cls(float(np.mean(seconds)), float(np.median(seconds)),
                   float(np.percentile(seconds, 90)), len(seconds))
