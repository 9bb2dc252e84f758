"""Benchmark: instance recognition on synthetic tabletop scenes rendered from real textured
scans, the source's Tables 2.3-2.5 and Figure 2.7 for our data, with the FPFH + RANSAC +
ICP baseline measured in the same run on the same scenes.

1. Training views: every library object on a turntable, one elevation, 360° (Willow-like).
2. Three splits written as benchmark datasets (``cases/<id>/inputs.msgpack`` +
   ``truth.json``) and read back from disk: ``single`` (one library object per scene, Table
   2.3), ``challenge`` (1-8 library objects, Table 2.4) and ``willow`` (with imposters,
   Table 2.5).
3. The baseline (``brass_recognition.baseline_fpfh``) and, when the package provides it,
   the recognizer (``train_library`` + ``Recognizer``) with its blending variants, on every
   scene; a scene that raises counts all its objects as missed.
4. Tables with the source's numbers beside ours, ADD-S recall at 10% of the diameter, time
   per scene, and translation / rotation error histograms as PNG.

Issue 5's check: if the baseline reaches an F-score of 0.99 on a split, that split is too
easy and the bench says so.

    .venv/bin/python services/recognition/bench/recognition.py \\
        [--scenes 50] [--library-size 35] [--width 640] [--views 36] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from brass_recognition.baseline_fpfh import BaselineConfig, FpfhBaseline
from brass_recognition.scenes import TrainingView, render_training_views
from brass_recognition.scenes_dataset import SplitConfig, read_cases, write_split
from brass_recognition.scenes_objects import OBJECTS_ROOT, library_labels
from tqdm import tqdm

from brass import PointCloud
from brass_datasets.recognition_metrics import (
    RecognitionSummary,
    SceneScore,
    failed_scene,
    score_scene,
    summarize,
)
from brass_datasets.render import Intrinsics

sys.path.insert(0, str(Path(__file__).parent))
from source_tables import SOURCE_TABLES

Detector = Callable[[PointCloud], list[tuple[str, np.ndarray]]]
TOO_EASY = 0.99


@dataclass
class MethodRun:
    method: str
    split: str
    scores: list[SceneScore] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)

    @property
    def summary(self) -> RecognitionSummary:
        return summarize(self.scores)


def run_method(name: str, detect: Detector, split: str, cases: list[Any],
               progress: bool) -> MethodRun:
    run = MethodRun(name, split)
    for case in tqdm(cases, desc=f"{name} on {split}", unit="scene", disable=not progress,
                     file=sys.stderr):
        start = time.perf_counter()
        try:
            found = detect(case.cloud)
        except Exception as exc:  # a failed scene is scored, never dropped
            run.scores.append(failed_scene(case.truth))
            run.errors.append(f"{case.case}: {type(exc).__name__}: {exc}")
            run.seconds.append(time.perf_counter() - start)
            continue
        run.seconds.append(time.perf_counter() - start)
        run.scores.append(score_scene([label for label, _ in found],
                                      [pose for _, pose in found], case.truth))
    return run


# -- the methods
def baseline_detector(views: dict[str, list[TrainingView]], single: bool) -> Detector:
    config = BaselineConfig(accept_fitness=0.0) if single else BaselineConfig()
    baseline = FpfhBaseline.from_training_views(views, config)

    def detect(cloud: PointCloud) -> list[tuple[str, np.ndarray]]:
        found = baseline.detect(cloud)
        if single:   # Table 2.3: no verification, the best-scoring object is the answer
            found = found[:1]
        return [(d.label, d.pose) for d in found]
    return detect


def recognizer_variants(views: dict[str, list[TrainingView]], args: argparse.Namespace,
                        notes: list[str]) -> dict[str, Detector]:
    """R's recognizer, trained here, in the variants of Tables 2.4-2.5; {} if absent."""
    try:
        from brass_recognition import Recognizer, train_library
    except ImportError as exc:
        notes.append(f"recognizer not run: brass_recognition has no Recognizer / "
                     f"train_library yet ({exc})")
        return {}
    start = time.perf_counter()
    try:
        library = train_library(views, args.out / "models", resolution=args.resolution,
                                blending_examples=args.blending_examples)
    except Exception as exc:  # the baseline's numbers still stand without it
        notes.append(f"recognizer not run: training failed: {type(exc).__name__}: {exc}")
        return {}
    notes.append(f"recognizer trained on {len(views)} objects in "
                 f"{time.perf_counter() - start:.0f} s "
                 f"({(time.perf_counter() - start) / len(views):.1f} s per object)")
    variants: dict[str, Any] = {"recognizer": None}
    try:
        from brass_recognition import DetectionConfig
        variants = {"recognizer [no blending]": DetectionConfig(blending=False),
                    "recognizer [blending]": DetectionConfig(blending=True, metafeatures=False),
                    "recognizer [blending+mf]": DetectionConfig(blending=True,
                                                                metafeatures=True)}
    except (ImportError, TypeError):
        pass
    detectors: dict[str, Detector] = {}
    for name, config in variants.items():
        try:
            recognizer = Recognizer(library) if config is None else Recognizer(
                library, config=config)
        except Exception as exc:
            notes.append(f"{name} not run: {type(exc).__name__}: {exc}")
            continue
        detectors[name] = _wrap(recognizer)
    return detectors


def _wrap(recognizer: Any) -> Detector:
    def detect(cloud: PointCloud) -> list[tuple[str, np.ndarray]]:
        return [(d.label, np.asarray(d.pose)) for d in recognizer.detect(cloud)]
    return detect


# -- the report
def table(title: str, source_key: str, runs: list[MethodRun]) -> str:
    lines = [title, f"{'method':34s} {'precision':>9s} {'recall':>7s} {'F-score':>7s} "
             f"{'ADD-S':>6s} {'s/scene':>7s} {'failed':>6s}"]
    for name, (p, r, f) in SOURCE_TABLES[source_key]:
        lines.append(f"{'source: ' + name:34s} {p:9.4f} {r:7.4f} {f:7.4f} {'':>6s} "
                     f"{'':>7s} {'':>6s}")
    for run in runs:
        s = run.summary
        lines.append(f"{'ours: ' + run.method:34s} {s.precision:9.4f} {s.recall:7.4f} "
                     f"{s.f_score:7.4f} {s.add_s_recall:6.3f} "
                     f"{np.median(run.seconds):7.2f} {s.failed:6d}")
    return "\n".join(lines)


def error_histograms(runs: list[MethodRun], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for run in runs:
        shifts = np.clip([1000 * e for s in run.scores for e in s.translation_error], 0, 49.9)
        angles = [e for s in run.scores for e in s.rotation_error_deg]
        axes[0].hist(shifts, bins=np.linspace(0, 50, 26), alpha=0.5, label=run.method)
        axes[1].hist(angles, bins=np.linspace(0, 180, 37), alpha=0.5, label=run.method)
    axes[0].set_xlabel("translation error of the model centre (mm; the last bin: >= 48)")
    axes[1].set_xlabel("rotation error (degrees; symmetric objects can be right at 180)")
    for ax in axes:
        ax.set_ylabel("correctly labelled objects")
        ax.legend(fontsize=8)
    fig.suptitle(f"Pose errors on the {runs[0].split} split (cf. the source's Figure 2.7)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=50, help="scenes per split (50)")
    parser.add_argument("--single-scenes", type=int, default=None,
                        help="scenes of the single-object split (default: --scenes)")
    parser.add_argument("--library-size", type=int, default=35, help="objects (35)")
    parser.add_argument("--width", type=int, default=640, help="image width, 4:3 (640)")
    parser.add_argument("--views", type=int, default=36, help="training views per object")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resolution", type=int, default=1,
                        help="the recognizer's training resolution (pixel stride)")
    parser.add_argument("--blending-examples", type=int, default=2000,
                        help="simulated occlusions for the recognizer's blending SVM")
    parser.add_argument("--baseline-only", action="store_true",
                        help="do not train or run the recognizer")
    parser.add_argument("--data", type=Path, default=Path("/tmp/brass_recognition_bench"),
                        help="where the splits are written as benchmark datasets")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    notes: list[str] = []
    labels = library_labels(args.library_size)
    k = Intrinsics.kinect(args.width, args.width * 3 // 4)

    start = time.perf_counter()
    views = {label: render_training_views(OBJECTS_ROOT / label, n_views=args.views,
                                          intrinsics=k, seed=args.seed)
             for label in tqdm(labels, desc="training views", unit="object",
                               disable=not progress, file=sys.stderr)}
    notes.append(f"training views: {args.views} per object for {len(labels)} objects in "
                 f"{time.perf_counter() - start:.0f} s")

    common = {"library_size": args.library_size, "width": args.width}
    splits = {"single": SplitConfig(split="challenge", scenes=args.single_scenes or args.scenes,
                                    seed=args.seed + 1000, min_objects=1, max_objects=1,
                                    **common),
              "challenge": SplitConfig(split="challenge", scenes=args.scenes, seed=args.seed,
                                       **common),
              "willow": SplitConfig(split="willow", scenes=args.scenes, seed=args.seed,
                                    **common)}
    cases = {}
    for name, config in splits.items():
        start = time.perf_counter()
        write_split(args.data / name, config, progress=progress)
        cases[name] = read_cases(args.data / name)
        notes.append(f"{name}: {len(cases[name])} scenes generated in "
                     f"{time.perf_counter() - start:.0f} s, written to {args.data / name}")

    methods: dict[str, dict[str, Detector]] = {
        "single": {"FPFH+RANSAC+ICP baseline": baseline_detector(views, single=True)},
        "challenge": {"FPFH+RANSAC+ICP baseline": baseline_detector(views, single=False)}}
    methods["willow"] = methods["challenge"]
    if not args.baseline_only:
        recognizers = recognizer_variants(views, args, notes)
        for split in methods:
            methods[split] = {**methods[split], **recognizers}
    else:
        notes.append("recognizer not run (--baseline-only)")

    runs: dict[str, list[MethodRun]] = {}
    for split, detectors in methods.items():
        runs[split] = [run_method(name, detect, split, cases[split], progress)
                       for name, detect in detectors.items()]

    report = [
        table("Table 2.3: single object instance recognition (one library object per scene)",
              "2.3", runs["single"]),
        table("Table 2.4: Challenge-like split (library objects only)", "2.4",
              runs["challenge"]),
        table("Table 2.5: Willow-like split (with imposters)", "2.5", runs["willow"]),
    ]
    for split in ("challenge", "willow"):
        baseline = runs[split][0].summary
        verdict = ("TOO EASY: make the benchmark harder" if baseline.f_score >= TOO_EASY
                   else "ok, below 0.99")
        report.append(f"issue 5 check, {split}: baseline F-score {baseline.f_score:.4f} "
                      f"-> {verdict}")
    for split in ("challenge", "willow"):
        path = args.out / f"pose_errors_{split}.png"
        error_histograms(runs[split], path)
        report.append(f"pose error histograms: {path}")
    for split_runs in runs.values():
        for run in split_runs:
            for error in run.errors[:3]:
                report.append(f"{run.method} on {run.split}: failed {error[:200]}")
    text = "\n\n".join(["\n".join(notes), *report])
    print(text)
    (args.out / "recognition.txt").write_text(text + "\n")
    (args.out / "recognition.json").write_text(json.dumps({
        "args": {k: str(v) for k, v in vars(args).items()},
        "runs": [{"method": r.method, "split": r.split, **asdict(r.summary),
                  "median_s_per_scene": float(np.median(r.seconds)), "errors": r.errors}
                 for split_runs in runs.values() for r in split_runs]}, indent=1) + "\n")


if __name__ == "__main__":
    main()
