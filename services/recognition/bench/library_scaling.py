"""Benchmark: how detection time and accuracy grow with the size of the model library
(issue 5: at most 2 s per 640×480 scene with 35 objects in the library, at most 60 s of
training per object, and the growth over 5, 10, 20 and 35 objects).

1. One library of the largest size is trained (``train_library``, blending weights
   included) from the turntable views of ``recognition.py``, each object's steps timed.
2. Each smaller library is a subset of those same models: the first *n* objects of
   ``scenes_objects.LIBRARY_ORDER``, keeping the blending weights learned on the whole
   library. Each size gets its own Challenge-like split (library objects only, 1-8 per
   scene, never more than the library holds) of the same number of scenes, drawn from its
   own objects and written as a benchmark dataset.
3. The recognizer with all components (dense queries, blending and metafeatures) on every
   scene: wall-clock seconds per scene (mean and 90th percentile), the per-step times of
   Table 2.9, and precision, recall and F-score at the trained threshold and with the
   thresholds chosen leave-one-scene-out, as ``recognition.py`` chooses them (the blending
   threshold, the colour ratio and the consistency check's two shares together). The smallest
   library, measured in the same run, is the baseline the growth is given against (on the
   median, which a scene stalled by other work on a shared machine does not move). The
   process's CPU seconds per scene (all its threads) are given beside the wall clock: other
   work on the machine lengthens the wall clock, not the CPU time.

    .venv/bin/python services/recognition/bench/library_scaling.py \\
        [--sizes 5 10 20 35] [--scenes 30] [--data DIR] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from brass_recognition import DetectionConfig
from brass_recognition.scenes_dataset import Case, SplitConfig
from brass_recognition.scenes_objects import LIBRARY_ORDER, library_labels

sys.path.insert(0, str(Path(__file__).parent))
from recognition_inputs import (
    SceneSeconds,
    TrainedLibrary,
    add_training_arguments,
    render_library_views,
    require_plotting,
    split_cases,
    train_timed,
)
from recognition_methods import RecognizerMethod
from recognition_report import training_time_table
from recognition_runs import MethodRun, run_method

SCENE_TARGET_S = 2.0          # per 640×480 scene with the 35-object library
TRAINING_TARGET_S = 60.0      # per object


@dataclass
class SizeRun:
    """The recognizer with an ``objects``-object sub-library on that size's scenes."""

    objects: int
    cases: list[Case]
    run: MethodRun
    index_s: float            # building the sub-library's search structures

    @property
    def seconds(self) -> SceneSeconds:
        return SceneSeconds.of(self.run.seconds)

    @property
    def cpu_seconds(self) -> SceneSeconds:
        return SceneSeconds.of(self.run.cpu_seconds)

    @property
    def objects_per_scene(self) -> float:
        return float(np.mean([len(c.truth["labels"]) for c in self.cases]))


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[5, 10, 20, 35],
                        help="library sizes, the largest is the one trained (5 10 20 35)")
    parser.add_argument("--scenes", type=int, default=30,
                        help="Challenge-like scenes per library size (30)")
    add_training_arguments(parser)
    parser.add_argument("--data", type=Path, default=Path("/tmp/brass_library_scaling"),
                        help="where the splits and the trained models are written")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results",
                        help="where the table, the plot and the JSON go (bench/results)")
    args = parser.parse_args()
    args.sizes = sorted(set(args.sizes))
    if not 1 <= args.sizes[0] <= args.sizes[-1] <= len(LIBRARY_ORDER):
        parser.error(f"--sizes must lie in 1..{len(LIBRARY_ORDER)}, got {args.sizes}")
    if args.scenes < 2:
        parser.error("--scenes must be at least 2 (leave-one-scene-out needs two)")
    return args


def run_size(trained: TrainedLibrary, size: int, args: argparse.Namespace) -> SizeRun:
    config = SplitConfig(split="challenge", scenes=args.scenes, seed=args.seed,
                         library_size=size, width=args.width)
    cases = split_cases(args.data / f"challenge_{size}", config, not args.quiet)
    start = time.perf_counter()
    library = trained.library.subset(library_labels(size))
    blended = library.blending is not None
    name = "recognizer [blending+mf]" if blended else "recognizer [no blending]"
    method = RecognizerMethod(name, library, DetectionConfig(blending=blended,
                                                             metafeatures=blended))
    index_s = time.perf_counter() - start
    return SizeRun(size, cases, run_method(method, f"challenge, {size} objects", cases,
                                           not args.quiet), index_s)


def scaling_table(runs: list[SizeRun]) -> str:
    """Seconds per scene and accuracy per library size, the smallest as the baseline."""
    base = runs[0].seconds.median
    lines = [f"{'':24s} {'wall s/scene':^20s} {'CPU s':>6s}",
             f"{'objects':>7s} {'scenes':>6s} {'obj/scene':>9s} {'mean':>6s} {'median':>6s} "
             f"{'p90':>6s} {'mean':>6s} {'x ' + str(runs[0].objects):>6s} {'index s':>7s} | "
             f"{'P':>6s} {'R':>6s} {'F':>6s} | {'P LOSO':>6s} {'R LOSO':>6s} {'F LOSO':>6s}  "
             "failed"]
    for r in runs:
        s, fixed, loso = r.seconds, r.run.summary, r.run.loso_summary
        assert loso is not None    # at least two scenes, checked in parse_args
        lines.append(f"{r.objects:7d} {s.scenes:6d} {r.objects_per_scene:9.2f} {s.mean:6.3f} "
                     f"{s.median:6.3f} {s.p90:6.3f} {r.cpu_seconds.mean:6.3f} "
                     f"{s.median / base:6.2f} {r.index_s:7.2f} | "
                     f"{fixed.precision:6.4f} {fixed.recall:6.4f} {fixed.f_score:6.4f} | "
                     f"{loso.precision:6.4f} {loso.recall:6.4f} {loso.f_score:6.4f}  "
                     f"{fixed.failed:6d}")
    return "\n".join(lines)


def step_means(runs: list[SizeRun]) -> tuple[list[dict[str, float]], list[str]]:
    """Each size's mean seconds per scene for each step of Table 2.9, and the steps, the
    costliest with the largest library first."""
    means = [r.run.mean_steps() for r in runs]
    steps = sorted({step for m in means for step in m}, key=lambda s: -means[-1].get(s, 0.0))
    return means, steps


def steps_table(runs: list[SizeRun]) -> str:
    """Table 2.9's steps, mean seconds per scene, one column per library size."""
    means, steps = step_means(runs)
    header = "".join(f" {f'{r.objects} objects':>11s}" for r in runs)
    lines = ["detection steps, mean seconds per scene", f"{'step':36s}{header}"]
    for step in steps:
        lines.append(f"{step:36s}" + "".join(f" {m.get(step, 0.0):11.3f}" for m in means))
    lines.append(f"{'sum of the steps':36s}" + "".join(f" {sum(m.values()):11.3f}"
                                                       for m in means))
    lines.append(f"{'wall clock':36s}" + "".join(f" {r.seconds.mean:11.3f}" for r in runs))
    return "\n".join(lines)


def verdict(seconds: float, target: float) -> str:
    return f"{seconds:.2f} s {'PASS' if seconds <= target else 'MISS'}"


def targets(trained: TrainedLibrary, runs: list[SizeRun]) -> list[str]:
    """The two speed targets against this run."""
    largest = runs[-1]
    objects = len(trained.per_object)
    if largest.objects == len(LIBRARY_ORDER):
        s = largest.seconds
        scene = (f"target <= {SCENE_TARGET_S:g} s per scene with {largest.objects} objects: "
                 f"mean {verdict(s.mean, SCENE_TARGET_S)}, p90 {verdict(s.p90, SCENE_TARGET_S)}")
    else:
        scene = (f"target per scene not checked: the largest library has {largest.objects} "
                 f"objects, the target is for {len(LIBRARY_ORDER)}")
    return [scene,
            f"target <= {TRAINING_TARGET_S:g} s training per object: "
            f"{verdict(trained.total_s / objects, TRAINING_TARGET_S)} with the blending weights "
            f"({trained.objects_s / objects:.2f} s for the models alone)"]


def seconds_plot(runs: list[SizeRun], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = [r.objects for r in runs]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(sizes, [r.seconds.mean for r in runs], "o-", label="wall clock, mean")
    ax.plot(sizes, [r.seconds.median for r in runs], "^-", label="wall clock, median")
    ax.plot(sizes, [r.seconds.p90 for r in runs], "s--", label="wall clock, p90")
    ax.plot(sizes, [r.cpu_seconds.mean for r in runs], "d-.", label="CPU time, mean")
    means, steps = step_means(runs)
    for step in steps[:4]:
        ax.plot(sizes, [m.get(step, 0.0) for m in means], ":", marker=".", label=step)
    ax.axhline(SCENE_TARGET_S, color="red", linewidth=0.8, label="target at 35 objects")
    ax.set_xlabel("objects in the library")
    height, width = runs[0].cases[0].cloud.xyz.shape[:2]
    ax.set_ylabel(f"seconds per {width}×{height} scene")
    ax.set_xticks(sizes)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    ax.set_title("Detection time against library size (Challenge-like scenes)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def size_json(r: SizeRun) -> dict[str, Any]:
    loso = r.run.loso_summary
    return {"objects": r.objects, "seconds": asdict(r.seconds),
            "seconds_per_scene": r.run.seconds, "cpu_seconds": asdict(r.cpu_seconds),
            "cpu_seconds_per_scene": r.run.cpu_seconds, "index_s": r.index_s,
            "mean_step_s_per_scene": r.run.mean_steps(), "summary": asdict(r.run.summary),
            "threshold": {"parameters": list(r.run.sweep.parameters),
                          "fixed": list(r.run.sweep.fixed)},
            "loso": None if loso is None else {**asdict(loso),
                                               "chosen_per_scene": r.run.loso_values},
            "errors": r.run.errors}


def load_note(when: str) -> str:
    """The machine's 1-minute load average: other work on a shared machine slows ours."""
    return f"{when}: load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def main() -> None:
    args = parse_args()
    require_plotting()
    args.out.mkdir(parents=True, exist_ok=True)
    progress = not args.quiet
    loads = [load_note("start")]
    labels = library_labels(args.sizes[-1])
    start = time.perf_counter()
    views = render_library_views(labels, args.views, args.width, args.seed, progress)
    notes = [f"training views: {args.views} per object for {len(labels)} objects at "
             f"{args.width}x{args.width * 3 // 4} in {time.perf_counter() - start:.0f} s"]
    trained = train_timed(views, args.data / "models", resolution=args.resolution,
                          blending_examples=args.blending_examples, progress=progress)
    notes.append(f"one library of {len(labels)} objects trained in {trained.total_s:.0f} s "
                 f"(resolution {args.resolution}, {args.blending_examples} blending "
                 f"examples); the smaller libraries are its first n objects")
    loads.append(load_note("after training"))
    runs = [run_size(trained, size, args) for size in args.sizes]
    loads.append(load_note("after detection"))
    notes.append(f"{args.scenes} Challenge-like scenes per size at "
                 f"{args.width}x{args.width * 3 // 4}, method {runs[0].run.method}; "
                 "s/scene is the fixed-threshold run, x n its median over the smallest library's, "
                 "LOSO the leave-one-scene-out threshold")
    plot = args.out / "library_scaling.png"
    seconds_plot(runs, plot)
    report = ["\n".join(notes + loads), scaling_table(runs), steps_table(runs),
              training_time_table(trained.per_object, trained.total_s,
                                  args.blending_examples),
              "\n".join([*targets(trained, runs), f"plot: {plot}"])]
    for r in runs:
        report += [f"{r.run.split}: failed {error[:200]}" for error in r.run.errors[:3]]
    text = "\n\n".join(report)
    print(text)
    (args.out / "library_scaling.txt").write_text(text + "\n")
    (args.out / "library_scaling.json").write_text(json.dumps({
        "args": {k: str(v) for k, v in vars(args).items()},
        "training": {"total_s": trained.total_s,
                     "per_object_steps_s": {label: t.steps
                                            for label, t in trained.per_object.items()}},
        "sizes": [size_json(r) for r in runs]}, indent=1) + "\n")


if __name__ == "__main__":
    main()
