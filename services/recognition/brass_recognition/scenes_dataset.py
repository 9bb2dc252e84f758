"""A split of the recognition benchmark as a benchmark dataset (contract 10 of DESIGN.md)::

    benchmark.json                 the BenchmarkSpec: task instance_recognition_<split>,
                                   method detect_objects
    library.json                   the library's labels, the split's settings
    cases/<id>/inputs.msgpack      {"point_cloud": PointCloud}: organized (H×W) xyz in the
                                   camera frame (NaN = no depth), rgb, CameraIntrinsics and
                                   gravity in the camera frame, Brass binary encoding
    cases/<id>/truth.json          labels present (library objects only), every object's
                                   pose in the camera frame, visible fraction, imposter flag
                                   and diameter, and surface points of the library objects
                                   (for ADD-S)

Splits: ``willow`` places 1-3 imposters among the library objects of most scenes (and, in a
quarter of the one-object scenes, only an imposter: the right answer is then nothing);
``challenge`` has library objects only. Every scene is seeded by (seed, split, index), so a
split is the same whatever the number of scenes asked for.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from brass import CameraIntrinsics, Encoding, PointCloud, decode
from brass_datasets.benchmark import (
    CASES_FOLDER,
    INPUTS_FILE,
    TRUTH_FILE,
    BenchmarkSpec,
    MetricKind,
    MetricSpec,
    ValueOf,
    write_case,
    write_spec,
)

from .scenes_imposters import procedural_imposter
from .scenes_layout import TestScene, compose_scene
from .scenes_objects import (
    DEFAULT_LIBRARY_SIZE,
    OBJECTS_ROOT,
    SceneObject,
    imposter_scans,
    library_labels,
    load_scan,
)

SPLITS = {"willow": 1, "challenge": 2}       # split name -> its seed stream
LIBRARY_FILE = "library.json"
TASK = "instance_recognition"     # + the split: a leaderboard per split, as in the source
METHOD = "detect_objects"
INPUT = "point_cloud"


@dataclass(frozen=True)
class SplitConfig:
    split: str = "challenge"
    scenes: int = 50
    seed: int = 0
    library_size: int = DEFAULT_LIBRARY_SIZE
    width: int = 640
    min_objects: int = 1
    max_objects: int = 8
    objects_root: Path = OBJECTS_ROOT
    models_dataset: str | None = None    # what `candidate_objects` maps to, if known
    labels: tuple[str, ...] = field(default=())  # a library other than the default order
    # real scans the Willow-like split may place as imposters beside a library of ``labels``
    # (without ``labels``: the scans that follow the library in LIBRARY_ORDER)
    imposters: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {sorted(SPLITS)}, got {self.split!r}")
        if self.scenes < 1:
            raise ValueError(f"scenes must be at least 1, got {self.scenes}")
        if not 1 <= self.min_objects <= self.max_objects:
            raise ValueError(f"need 1 <= min_objects <= max_objects, got {self.min_objects}"
                             f" and {self.max_objects}")
        if self.width < 64 or self.width % 4:
            raise ValueError(f"width must be a multiple of 4 and at least 64, got "
                             f"{self.width}")
        library_labels(self.library_size)   # validates the size
        if self.imposters and not self.labels:
            raise ValueError("imposters are given with a library of labels; without one they "
                             "are the scans that follow the library in LIBRARY_ORDER")
        known = sorted(set(self.imposters) & set(self.labels))
        if known:
            raise ValueError(f"imposters must not be library objects, got {known}")

    @property
    def library(self) -> list[str]:
        return list(self.labels) if self.labels else library_labels(self.library_size)

    @property
    def imposter_pool(self) -> list[str]:
        return list(self.imposters) if self.labels else imposter_scans(self.library_size)


def scene_rng(config: SplitConfig, index: int) -> np.random.Generator:
    return np.random.default_rng([config.seed, SPLITS[config.split], index])


def choose_objects(config: SplitConfig, rng: np.random.Generator,
                   ) -> tuple[list[SceneObject], list[bool]]:
    library = config.library
    count = int(rng.integers(config.min_objects, min(config.max_objects, len(library)) + 1))
    imposters = 0
    if config.split == "willow":
        if count == 1:
            imposters = int(rng.random() < 0.25)
        else:
            imposters = int(rng.integers(1, min(3, count - 1) + 1))
    chosen = rng.choice(len(library), count - imposters, replace=False)
    objects = [load_scan(library[int(i)], config.objects_root) for i in chosen]
    pool = list(config.imposter_pool)
    for n in range(imposters):
        if pool and rng.random() < 0.5:
            objects.append(load_scan(pool.pop(int(rng.integers(len(pool)))),
                                     config.objects_root))
        else:
            objects.append(procedural_imposter(rng, n))
    flags = [False] * (count - imposters) + [True] * imposters
    order = rng.permutation(count)
    return [objects[i] for i in order], [flags[i] for i in order]


def generate_scene(config: SplitConfig, index: int) -> TestScene:
    rng = scene_rng(config, index)
    objects, imposter = choose_objects(config, rng)
    return compose_scene(objects, imposter, rng, config.width)


def scene_cloud(scene: TestScene) -> PointCloud:
    """The scene as the service's input."""
    k = scene.intrinsics
    return PointCloud(xyz=scene.points, rgb=scene.rgb,
                      intrinsics=CameraIntrinsics(width=k.width, height=k.height, fx=k.fx,
                                                  fy=k.fy, cx=k.cx, cy=k.cy),
                      gravity=scene.gravity.astype(np.float64), frame="camera")


def scene_truth(config: SplitConfig, index: int, scene: TestScene) -> dict[str, Any]:
    library = [o for o in scene.objects if not o.imposter]
    return {
        "split": config.split, "scene": index,
        "labels": sorted(o.label for o in library),
        "object_count": len(library),
        "objects": [{"label": o.label, "imposter": o.imposter,
                     "pose": np.round(o.camera_from_object, 6).tolist(),
                     "visible_fraction": round(o.visible_fraction, 4),
                     "diameter": round(o.diameter, 5)} for o in scene.objects],
        "model_points": {o.label: np.round(o.model_points, 5).tolist() for o in library},
    }


def benchmark_spec(config: SplitConfig) -> BenchmarkSpec:
    return BenchmarkSpec(
        task=f"{TASK}_{config.split}", method=METHOD,
        description=f"Synthetic tabletop scenes ({config.split} split, "
                    f"{config.library_size}-object library) rendered from real textured "
                    "scans; precision, recall and F-score over (scene, label) pairs (every "
                    "library object present counts; the bench's own scorer, "
                    "brass_datasets.recognition_metrics, also scores poses by ADD-S and "
                    "lets objects under 10% visible be optional)",
        reference_service="brass/instance_recognition",
        data_mapping={"candidate_objects": config.models_dataset} if config.models_dataset
        else {},
        metrics=[
            MetricSpec(name="f_score", kind=MetricKind.F_SCORE, output="labels",
                       truth="labels", description="F-score of the labels reported against "
                       "the library objects in the scene, pooled over (scene, label) pairs"),
            MetricSpec(name="precision", kind=MetricKind.PRECISION, output="labels",
                       truth="labels", description="reported labels that are in the scene"),
            MetricSpec(name="recall", kind=MetricKind.RECALL, output="labels",
                       truth="labels", description="library objects in the scene reported"),
            MetricSpec(name="answered", kind=MetricKind.SUCCESS_RATE,
                       description="fraction of scenes answered without an error"),
            MetricSpec(name="object_count_error", kind=MetricKind.ABSOLUTE_ERROR,
                       output="labels", of=ValueOf.LENGTH, truth="object_count",
                       failure_value=float(config.max_objects),
                       description="|objects reported - library objects present|"),
        ],
        primary_metric="f_score")


def case_id(config: SplitConfig, index: int) -> str:
    return f"{config.split}_{index:04d}"


def write_split(root: Path, config: SplitConfig, progress: bool = True) -> int:
    """Write ``config.scenes`` scenes under ``root``; returns how many."""
    from tqdm import tqdm

    root = Path(root)
    write_spec(root, benchmark_spec(config))
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(config).items()}
    (root / LIBRARY_FILE).write_text(json.dumps(
        {"library": config.library, "imposter_scans": config.imposter_pool,
         "config": settings}, indent=1) + "\n")
    for index in tqdm(range(config.scenes), desc=f"{config.split} scenes", unit="scene",
                      disable=not progress):
        scene = generate_scene(config, index)
        write_case(root, case_id(config, index), {INPUT: ("PointCloud", scene_cloud(scene))},
                   scene_truth(config, index, scene))
    return config.scenes


@dataclass(frozen=True)
class Case:
    case: str
    cloud: PointCloud
    truth: dict[str, Any]


def read_library(root: Path) -> dict[str, Any]:
    return dict(json.loads((Path(root) / LIBRARY_FILE).read_text()))


def read_cases(root: Path) -> list[Case]:
    """The cases of a split folder written by ``write_split``, in order."""
    cases = []
    for folder in sorted((Path(root) / CASES_FOLDER).iterdir()):
        inputs = decode((folder / INPUTS_FILE).read_bytes(), Encoding.BINARY)
        cloud = PointCloud.validate(inputs[INPUT], f"{folder.name}: input {INPUT!r}")
        cases.append(Case(folder.name, cloud, json.loads((folder / TRUTH_FILE).read_text())))
    return cases
