"""The benchmark datasets that ship with Brass, registered by ``brass up`` so that
``brass bench run`` works out of the box.

``brass/pointcloud_crop_bench`` (task ``pointcloud-crop``): the bundled
``brass/pointcloud_filter``'s ``crop`` on seeded random clouds, unorganized and organized
with missing (NaN) points; the truth is the number of valid points inside the box (kept)
and outside it (removed), counted here independently of the filter's code.

The other bundled benchmarks, and the data datasets they map, come from the service
packages that define them (``BUNDLED_PROVIDERS``: a module with a ``bundled_datasets()``),
registered when the package is installed.
"""

from __future__ import annotations

import importlib
import logging
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from brass import NotFound, PointCloud
from brass._digest import file_digest
from brass._references import DatasetRef
from brass._resources import dataset_tree

from .benchmark import BenchmarkSpec, MetricKind, MetricSpec, ValueOf, write_case, write_spec

log = logging.getLogger("brass.datasets")

CROP_BENCH = "brass/pointcloud_crop_bench"
CROP_POINTS = 2000


def crop_spec() -> BenchmarkSpec:
    return BenchmarkSpec(
        task="pointcloud-crop", method="crop", reference_service="brass/pointcloud_filter",
        description="Crop seeded random point clouds (unorganized, and organized with "
        "missing points) to an axis-aligned box; truth is the number of valid points "
        "inside (kept) and outside (removed) the box.",
        metrics=[
            MetricSpec(name="kept_exact", kind=MetricKind.EXACT_MATCH, output="point_cloud",
                       of=ValueOf.POINT_COUNT, truth="kept",
                       description="fraction of cases with exactly the right points kept"),
            MetricSpec(name="removed_exact", kind=MetricKind.EXACT_MATCH, output="removed",
                       truth="removed", description="fraction of cases with the right "
                       "'removed' count"),
            MetricSpec(name="kept_abs_error", kind=MetricKind.ABSOLUTE_ERROR,
                       output="point_cloud", of=ValueOf.POINT_COUNT, truth="kept",
                       failure_value=CROP_POINTS, description="mean |kept - truth| in "
                       "points; a failed case counts as the whole cloud"),
            MetricSpec(name="success_rate", kind=MetricKind.SUCCESS_RATE,
                       description="fraction of cases that answered"),
        ],
        primary_metric="kept_exact")


def _crop_truth(xyz: np.ndarray, low: np.ndarray, high: np.ndarray) -> dict[str, int]:
    points = xyz.reshape(-1, 3)
    valid = ~np.isnan(points).any(axis=1)
    inside = valid & (points >= low).all(axis=1) & (points <= high).all(axis=1)
    return {"kept": int(inside.sum()), "removed": int((valid & ~inside).sum())}


def write_crop_benchmark(root: Path, cases: int = 12, seed: int = 8) -> BenchmarkSpec:
    """The crop benchmark's files under ``root``: ``cases`` cases, the last two
    organized (48×64 with 10% missing points)."""
    rng = np.random.default_rng(seed)
    spec = crop_spec()
    write_spec(root, spec)
    for index in range(cases):
        organized = index >= cases - 2
        if organized:
            xyz = rng.uniform(-1, 1, size=(48, 64, 3)).astype(np.float32)
            xyz[rng.random((48, 64)) < 0.1] = np.nan
        else:
            xyz = rng.uniform(-1, 1, size=(CROP_POINTS, 3)).astype(np.float32)
        corners = np.sort(rng.uniform(-1, 1, size=(2, 3)), axis=0)
        write_case(root, f"{index:03d}", {
            "point_cloud": ("PointCloud", PointCloud(xyz=xyz)),
            "box_min": ("Vector", corners[0]), "box_max": ("Vector", corners[1]),
            "organized": ("Bool", organized)}, _crop_truth(xyz, corners[0], corners[1]))
    return spec


@dataclass(frozen=True)
class BundledDataset:
    """A dataset ``brass up`` registers: ``write`` puts its files in an empty folder; a
    benchmark dataset also has its ``spec``. A ``deferred`` one takes minutes to write
    (rendering, training), so ``brass up`` registers it from a background process once the
    platform serves (``brass_registry.deferred``); its ``fingerprint`` is a digest of all it
    is made from, so that it is made once, not at every ``brass up``."""

    dataset: str
    write: Callable[[Path], Any]
    spec: Callable[[], BenchmarkSpec] | None = None
    deferred: bool = False
    fingerprint: Callable[[], str] | None = None


#: Modules of service packages that bundle datasets (skipped when not installed).
BUNDLED_PROVIDERS = ("brass_cloth_disambiguation.benchmark", "brass_recognition.scenes_bundled")


def bundled_datasets() -> list[BundledDataset]:
    """Every bundled dataset of the installed packages, the crop benchmark first."""
    found = [BundledDataset(CROP_BENCH, write_crop_benchmark, crop_spec)]
    for module_name in BUNDLED_PROVIDERS:
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            log.info("bundled datasets of %s skipped: not installed (%s)", module_name, exc)
            continue
        found += module.bundled_datasets()
    return found


def bundled_specs() -> dict[str, BenchmarkSpec]:
    """The bundled benchmarks' specs, by task."""
    return {s.task: s for s in (b.spec() for b in bundled_datasets() if b.spec is not None)}


def _digests(root: Path, current: dict[str, str]) -> dict[str, str]:
    """The blob names of a tree's files, each made as its file's ``current`` name was (so
    that a head stored under older names compares equal to the same files)."""
    return {rel: file_digest(path, current.get(rel)) for rel, path in dataset_tree(root).items()}


def register_bundled_benchmarks(store: Any, deferred: bool = False,
                                on_ready: Callable[[str], None] | None = None) -> list[str]:
    """Push each bundled dataset (the deferred ones, or the others) whose files differ from
    its dataset's head (a DatasetStore of the registry), in order; the datasets that got a
    new version. A dataset with a ``fingerprint`` is not even written when its head was
    made from the same one (the version's message records it)."""
    pushed = []
    for bundled in bundled_datasets():
        if bundled.deferred != deferred:
            continue
        message = "bundled dataset"
        if bundled.fingerprint is not None:
            message += f" (made from {bundled.fingerprint()})"
        try:
            head = store.resolve(DatasetRef.parse(bundled.dataset))
            current = {p: e.blob for p, e in head.files.items()}
        except NotFound:
            head, current = None, {}
        recorded = head is not None and head.message == message
        if not (bundled.fingerprint is not None and recorded):
            with tempfile.TemporaryDirectory(prefix="brass-bench-") as tmp:
                root = Path(tmp)
                bundled.write(root)
                if current != _digests(root, current) or not recorded:
                    store.push_directory(root, bundled.dataset, message, "brass",
                                         public=True)
                    pushed.append(bundled.dataset)
        if on_ready is not None:
            on_ready(bundled.dataset)
    return pushed
