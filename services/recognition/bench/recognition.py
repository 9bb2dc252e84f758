"""Benchmark: instance recognition on synthetic tabletop scenes rendered from real textured
scans, the source's Tables 2.3-2.9 and Figure 2.7 for our data, with the FPFH + RANSAC +
ICP baseline measured in the same run on the same scenes.

1. Training views: every library object on a turntable, one elevation, 360° (Willow-like).
2. Three splits written as benchmark datasets (``cases/<id>/inputs.msgpack`` +
   ``truth.json``) and read back from disk: ``single`` (one library object per scene, Table
   2.3), ``challenge`` (1-8 library objects, Table 2.4) and ``willow`` (with imposters,
   Table 2.5).
3. The baseline (``brass_recognition.baseline_fpfh``) and the recognizer (``train_library``
   + ``Recognizer``, training timed per step) with its blending variants on every scene,
   and on the Challenge- and Willow-like splits the sparse/dense ablations (Tables 2.6,
   2.7); a scene that raises counts all its objects as missed.
4. Every method at its fixed acceptance threshold and, as Section 2.3.2 does, with the
   thresholds chosen leave-one-scene-out (with blending, the blending threshold and the
   colour ratio together, with the consistency check's two shares): each scene is scored
   at the setting of the method's grid (``recognition_methods``) with the best F-score on
   the split's other scenes.
5. Tables with the source's numbers beside ours, ADD-S recall at 10% of the diameter, time
   per scene, seconds per training and detection stage (Tables 2.8, 2.9), and translation /
   rotation error histograms as PNG.

Issue 5's check: if the baseline reaches an F-score of 0.99 on a split, that split is too
easy and the bench says so.

Two object libraries (``--library``): ``scans``, the shared textured scans in
``LIBRARY_ORDER`` (the Willow-like split's real imposters are the scans left out), and
``ycb``, the fifteen YCB-derived scans the product may ship (weakly textured; its
imposters are the other scans: packages, cups, markers, holders, a stapler, a hammer, and
any YCB-derived scan left out by ``--library-size``, besides procedural shapes).

    .venv/bin/python services/recognition/bench/recognition.py \\
        [--library scans|ycb] [--scenes 50] [--library-size 35] [--width 640] [--views 36] \\
        [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from brass_recognition import DetectionConfig, ModelLibrary, Timings
from brass_recognition.scenes import TrainingView
from brass_recognition.scenes_dataset import SplitConfig

sys.path.insert(0, str(Path(__file__).parent))
from recognition_inputs import (
    LIBRARIES,
    add_training_arguments,
    bench_library,
    render_library_views,
    require_plotting,
    split_cases,
    train_timed,
)
from recognition_methods import BaselineMethod, RecognizerMethod
from recognition_report import (
    detection_time_table,
    keypoint_blending_table,
    mistakes_listing,
    results_table,
    sparse_dense_table,
    training_time_table,
)
from recognition_runs import Method, MethodRun, run_method

TOO_EASY = 0.99
BASELINE = "FPFH+RANSAC+ICP baseline"

# Tables 2.3-2.5, on every split
MAIN_VARIANTS = {
    "recognizer [no blending]": DetectionConfig(blending=False),
    "recognizer [blending]": DetectionConfig(blending=True, metafeatures=False),
    "recognizer [blending+mf]": DetectionConfig(blending=True, metafeatures=True),
}
ALL_COMPONENTS = "recognizer [blending+mf]"
# Table 2.6, on the Challenge- and Willow-like splits: (model, query) -> configuration
SPARSE_DENSE = {(model, query): DetectionConfig(blending=False, verification=False,
                                                keypoint_models=model == "sparse",
                                                keypoint_queries=query == "sparse")
                for model in ("sparse", "dense") for query in ("sparse", "dense")}
# Table 2.7: keypoint queries against the dense models, blended; its no-blending row is
# Table 2.6's dense-model, sparse-query run
KEYPOINT_BLENDING = {
    "blending": DetectionConfig(blending=True, metafeatures=False, keypoint_queries=True),
    "blending+mf": DetectionConfig(blending=True, metafeatures=True, keypoint_queries=True),
}


def sparse_dense_name(model: str, query: str) -> str:
    return f"recognizer [{model} models, {query} queries]"


def keypoint_name(variant: str) -> str:
    return f"recognizer [keypoint queries, {variant}]"


@dataclass
class RecognizerSetup:
    """The trained recognizer's methods and how long training took, step by step."""

    main: dict[str, Method]
    ablations: dict[str, Method]
    per_object: dict[str, Timings] = field(default_factory=dict)
    total_s: float = 0.0


def recognizer_setup(views: dict[str, list[TrainingView]], args: argparse.Namespace,
                     notes: list[str]) -> RecognizerSetup | None:
    """The recognizer trained here, in the variants of Tables 2.3-2.7; None if training
    fails (the baseline's numbers still stand)."""
    if args.models is not None:
        library, per_object, total = ModelLibrary.load(args.models), {}, 0.0
        notes.append(f"recognizer loaded from {args.models}, not trained here (no Table 2.8)")
    else:
        try:
            trained = train_timed(views, args.out / "models", resolution=args.resolution,
                                  blending_examples=args.blending_examples,
                                  progress=not args.quiet)
        except Exception as exc:
            notes.append(f"recognizer not run: training failed: {type(exc).__name__}: {exc}")
            return None
        library, per_object, total = trained.library, trained.per_object, trained.total_s
        notes.append(f"recognizer trained on {len(views)} objects in {total:.0f} s "
                     f"({total / len(views):.1f} s per object)")
    blended = library.blending is not None
    main: dict[str, Method] = {
        name: RecognizerMethod(name, library, config)
        for name, config in MAIN_VARIANTS.items() if blended or not config.blending}
    ablations: dict[str, Method] = {
        sparse_dense_name(*key): RecognizerMethod(sparse_dense_name(*key), library, config)
        for key, config in SPARSE_DENSE.items()}
    if blended:
        ablations.update({keypoint_name(v): RecognizerMethod(keypoint_name(v), library, c)
                          for v, c in KEYPOINT_BLENDING.items()})
    else:
        notes.append("no blending variants: --blending-examples 0 trains no blending weights")
    return RecognizerSetup(main, ablations, per_object, total)


# -- the report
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


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenes", type=int, default=50, help="scenes per split (50)")
    parser.add_argument("--single-scenes", type=int, default=None,
                        help="scenes of the single-object split (default: --scenes)")
    parser.add_argument("--library", choices=LIBRARIES, default="scans",
                        help="scans: the shared textured scans; ycb: the YCB-derived ones "
                             "the product may ship (scans)")
    parser.add_argument("--library-size", type=int, default=None,
                        help="objects, the first of the library's order (all: 35 scans, "
                             "15 YCB-derived)")
    add_training_arguments(parser)
    parser.add_argument("--baseline-only", action="store_true",
                        help="do not train or run the recognizer")
    parser.add_argument("--models", type=Path, default=None,
                        help="load the recognizer's model library from this folder (an "
                             "earlier run's OUT/models) instead of training it")
    parser.add_argument("--data", type=Path, default=Path("/tmp/brass_recognition_bench"),
                        help="where the splits are written as benchmark datasets")
    parser.add_argument("--out", type=Path, default=None,
                        help="where results go (bench/results, bench/results/ycb for the "
                             "YCB-derived library)")
    args = parser.parse_args()
    if args.out is None:
        results = Path(__file__).parent / "results"
        args.out = results if args.library == "scans" else results / args.library
    return args


def run_json(run: MethodRun) -> dict[str, Any]:
    loso = run.loso_summary
    return {"method": run.method, "split": run.split, **asdict(run.summary),
            "median_s_per_scene": float(np.median(run.seconds)) if run.seconds else None,
            "threshold": {"parameters": list(run.sweep.parameters),
                          "fixed": list(run.sweep.fixed),
                          "values": [list(v) for v in run.sweep.values]},
            "loso": None if loso is None else {**asdict(loso),
                                               "chosen_per_scene": run.loso_values},
            "mean_step_s_per_scene": run.mean_steps(), "errors": run.errors,
            "loso_mistakes": [{"case": case, "missed": score.missed,
                               "false_labels": score.false_labels}
                              for case, score in run.loso_mistakes]}


def main() -> None:
    args = parse_args()
    require_plotting()
    args.out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    notes: list[str] = []
    labels, imposters = bench_library(args.library, args.library_size)

    start = time.perf_counter()
    views = render_library_views(labels, args.views, args.width, args.seed, progress)
    notes.append(f"training views: {args.views} per object for {len(labels)} objects "
                 f"({args.library} library) in "
                 f"{time.perf_counter() - start:.0f} s")

    common: dict[str, Any] = {"library_size": len(labels)}
    if args.library == "ycb":
        common.update(labels=tuple(labels), imposters=imposters)
    common["width"] = args.width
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
        cases[name] = split_cases(args.data / name, config, progress)
        notes.append(f"{name}: {len(cases[name])} scenes generated in "
                     f"{time.perf_counter() - start:.0f} s, written to {args.data / name}")

    multi = BaselineMethod(BASELINE, views, single=False)
    methods: dict[str, list[Method]] = {"single": [BaselineMethod(BASELINE, views, single=True)],
                                        "challenge": [multi], "willow": [multi]}
    setup = None
    if not args.baseline_only:
        setup = recognizer_setup(views, args, notes)
    else:
        notes.append("recognizer not run (--baseline-only)")
    if setup is not None:
        for split in methods:
            methods[split] += setup.main.values()
            if split != "single":
                methods[split] += setup.ablations.values()

    runs: dict[str, dict[str, MethodRun]] = {
        split: {m.name: run_method(m, split, cases[split], progress) for m in split_methods}
        for split, split_methods in methods.items()}
    if any(len(c) < 2 for c in cases.values()):
        notes.append("no leave-one-scene-out rows for a split of fewer than 2 scenes")

    main_names = [BASELINE, *MAIN_VARIANTS]
    report = [
        results_table("Table 2.3: single object instance recognition (one library object per "
                      "scene)", "2.3", [r for n, r in runs["single"].items() if n in main_names]),
        results_table("Table 2.4: Challenge-like split (library objects only)", "2.4",
                      [r for n, r in runs["challenge"].items() if n in main_names]),
        results_table("Table 2.5: Willow-like split (with imposters)", "2.5",
                      [r for n, r in runs["willow"].items() if n in main_names]),
    ]
    if setup is not None:
        report += recognizer_tables(runs, setup, args)
        report += [mistakes_listing(runs[split][ALL_COMPONENTS]) for split in runs
                   if ALL_COMPONENTS in runs[split]]
    for split in ("challenge", "willow"):
        baseline = runs[split][BASELINE].summary
        verdict = ("TOO EASY: make the benchmark harder" if baseline.f_score >= TOO_EASY
                   else "ok, below 0.99")
        report.append(f"issue 5 check, {split}: baseline F-score {baseline.f_score:.4f} "
                      f"-> {verdict}")
    for split in ("challenge", "willow"):
        path = args.out / f"pose_errors_{split}.png"
        error_histograms([r for n, r in runs[split].items() if n in main_names], path)
        report.append(f"pose error histograms: {path}")
    for split_runs in runs.values():
        for run in split_runs.values():
            for error in run.errors[:3]:
                report.append(f"{run.method} on {run.split}: failed {error[:200]}")
    text = "\n\n".join(["\n".join(notes), *report])
    print(text)
    (args.out / "recognition.txt").write_text(text + "\n")
    training = None if setup is None else {
        "total_s": setup.total_s,
        "per_object_steps_s": {label: t.steps for label, t in setup.per_object.items()}}
    (args.out / "recognition.json").write_text(json.dumps({
        "args": {k: str(v) for k, v in vars(args).items()},
        "training": training,
        "runs": [run_json(r) for split_runs in runs.values() for r in split_runs.values()]},
        indent=1) + "\n")


def recognizer_tables(runs: dict[str, dict[str, MethodRun]], setup: RecognizerSetup,
                      args: argparse.Namespace) -> list[str]:
    """Tables 2.6-2.9 from the recognizer's runs."""
    sparse_dense = {(model, query, split): runs[split][sparse_dense_name(model, query)]
                    for model, query in SPARSE_DENSE for split in ("challenge", "willow")}
    keypoint = {(split, ""): runs[split][sparse_dense_name("dense", "sparse")]
                for split in ("challenge", "willow")}
    keypoint.update({(split, variant): runs[split][keypoint_name(variant)]
                     for variant in KEYPOINT_BLENDING for split in ("challenge", "willow")
                     if keypoint_name(variant) in runs[split]})
    timed = {column: runs["challenge"][name] for column, name in (
        ("dense queries", ALL_COMPONENTS),
        ("keypoint queries", keypoint_name("blending+mf")))
        if name in runs["challenge"]}
    if not timed:
        timed = {"no blending": runs["challenge"]["recognizer [no blending]"]}
    training = ([training_time_table(setup.per_object, setup.total_s, args.blending_examples)]
                if setup.per_object else [])
    return [sparse_dense_table(sparse_dense), keypoint_blending_table(keypoint), *training,
            detection_time_table(timed)]


if __name__ == "__main__":
    main()
