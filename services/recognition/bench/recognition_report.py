"""The bench's tables, the source's numbers beside ours: Tables 2.3-2.5 (fixed and
leave-one-scene-out thresholds), 2.6 (sparse vs dense models and queries), 2.7 (keypoint
queries with blending), 2.8 and 2.9 (seconds per training and test stage)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from brass_recognition import Timings
from recognition_runs import MethodRun
from source_tables import (
    SOURCE_BLENDING_EXAMPLES,
    SOURCE_BLENDING_SECONDS,
    SOURCE_KEYPOINT_BLENDING,
    SOURCE_SPARSE_DENSE,
    SOURCE_TABLES,
    SOURCE_TEST_SECONDS,
    SOURCE_TEST_TOTAL,
    SOURCE_TRAINING_SECONDS,
    SOURCE_TRAINING_TOTAL,
)

from brass_datasets.recognition_metrics import RecognitionSummary

SPLIT_DATASET = {"challenge": "Challenge", "willow": "Willow"}


def _prf(s: RecognitionSummary | None) -> str:
    if s is None:
        return f"{'-':>6s} {'-':>6s} {'-':>6s}"
    return f"{s.precision:6.4f} {s.recall:6.4f} {s.f_score:6.4f}"


def _source_prf(prf: tuple[float, float, float]) -> str:
    return " ".join(f"{v:6.4f}" for v in prf)


def _chosen(run: MethodRun) -> str:
    values = run.loso_values
    if not values:
        return "-"
    ranges = []
    for column in zip(*values, strict=True):
        low, high = min(column), max(column)
        ranges.append(f"{low:.3g}" if low == high else f"{low:.3g}..{high:.3g}")
    return ", ".join(ranges)


def results_table(title: str, source_key: str, runs: list[MethodRun]) -> str:
    """Tables 2.3-2.5: each method at its fixed threshold and with the threshold chosen
    leave-one-scene-out (the values chosen over the scenes in the last column)."""
    lines = [title, f"{'method':36s} {'precision':>9s} {'recall':>7s} {'F-score':>7s} "
             f"{'ADD-S':>6s} {'s/scene':>7s} {'failed':>6s}  threshold"]
    for name, (p, r, f) in SOURCE_TABLES[source_key]:
        lines.append(f"{'source: ' + name:36s} {p:9.4f} {r:7.4f} {f:7.4f}")
    for run in runs:
        s, fixed = run.summary, run.sweep.describe(run.sweep.fixed)
        lines.append(f"{'ours: ' + run.method:36s} {s.precision:9.4f} {s.recall:7.4f} "
                     f"{s.f_score:7.4f} {s.add_s_recall:6.3f} {np.median(run.seconds):7.2f} "
                     f"{s.failed:6d}  {run.sweep.parameter} = {fixed}")
        loso = run.loso_summary
        if loso is not None:
            lines.append(f"{'ours: ' + run.method + ', LOSO':36s} {loso.precision:9.4f} "
                         f"{loso.recall:7.4f} {loso.f_score:7.4f} {loso.add_s_recall:6.3f} "
                         f"{'':7s} {loso.failed:6d}  {run.sweep.parameter} = {_chosen(run)}")
    return "\n".join(lines)


def mistakes_listing(run: MethodRun) -> str:
    """What ``run`` gets wrong at its leave-one-scene-out choice, scene by scene: the
    objects missed with how much of each was visible, the labels reported falsely."""
    title = f"What {run.method} gets wrong on the {run.split} split, leave-one-scene-out"
    mistakes = run.loso_mistakes
    if run.loso_choices is None:
        return f"{title}: no leave-one-scene-out choice (fewer than 2 scenes)"
    if not mistakes:
        return f"{title}: nothing"
    lines = [title]
    for case, score in mistakes:
        parts = []
        if score.missed:
            parts.append("missed " + ", ".join(f"{label} ({visible:.0%} visible)"
                                               for label, visible in score.missed))
        if score.false_labels:
            parts.append("reported but not there " + ", ".join(score.false_labels))
        lines.append(f"  {case}: {'; '.join(parts)}")
    return "\n".join(lines)


def sparse_dense_table(runs: Mapping[tuple[str, str, str], MethodRun]) -> str:
    """Table 2.6 in the source's layout; ``runs`` by (model, query, split)."""
    lines = ["Table 2.6: sparse (SIFT keypoint) vs dense models and queries, RANSAC scores "
             "and the ratio test only",
             f"{'model':7s} {'query':7s} {'dataset':10s} | {'source P, R, F':20s} | "
             f"{'ours, fixed':20s} | {'ours, LOSO':20s} | ratio_nn chosen"]
    for model in ("sparse", "dense"):
        for query in ("sparse", "dense"):
            for split, dataset in SPLIT_DATASET.items():
                run = runs.get((model, query, split))
                if run is None:
                    continue
                source = SOURCE_SPARSE_DENSE[model, query, dataset]
                lines.append(f"{model:7s} {query:7s} {dataset:10s} | {_source_prf(source)} | "
                             f"{_prf(run.summary)} | {_prf(run.loso_summary)} | "
                             f"{_chosen(run)}")
    return "\n".join(lines)


def keypoint_blending_table(runs: Mapping[tuple[str, str], MethodRun]) -> str:
    """Table 2.7; ``runs`` by (split, variant), variant "" for no blending."""
    lines = ["Table 2.7: keypoint (sparse) queries against dense models, with blending",
             f"{'experiment':24s} | {'source P, R, F':20s} | {'ours, fixed':20s} | "
             f"{'ours, LOSO':20s} | threshold chosen"]
    for split, dataset in SPLIT_DATASET.items():
        for variant in ("", "blending", "blending+mf"):
            run = runs.get((split, variant))
            if run is None:
                continue
            name = f"{dataset} [{variant}]" if variant else dataset
            source = SOURCE_KEYPOINT_BLENDING[dataset, variant]
            lines.append(f"{name:24s} | {_source_prf(source)} | {_prf(run.summary)} | "
                         f"{_prf(run.loso_summary)} | {run.sweep.parameter} {_chosen(run)}")
    return "\n".join(lines)


def training_time_table(per_object: Mapping[str, Timings], total_s: float,
                        blending_examples: int) -> str:
    """Table 2.8: average seconds per object of each training step, measured in this run;
    the blending weights' time is the training's total less the objects' steps."""
    ours = {step: float(np.mean([t.steps.get(step, 0.0) for t in per_object.values()]))
            for step in {s for t in per_object.values() for s in t.steps}}
    lines = ["Table 2.8: training, average seconds per object",
             f"{'training step':36s} {'source':>8s} {'ours':>8s}"]
    for step, seconds in SOURCE_TRAINING_SECONDS:
        lines.append(f"{step:36s} {seconds:8.1f} {ours.pop(step, 0.0):8.2f}")
    for step in sorted(ours):   # ours only, e.g. the sparse keypoint models
        lines.append(f"{step + ' *':36s} {'-':>8s} {ours[step]:8.2f}")
    object_total = sum(sum(t.steps.values()) for t in per_object.values())
    lines.append(f"{'Total':36s} {SOURCE_TRAINING_TOTAL:8.1f} "
                 f"{object_total / max(len(per_object), 1):8.2f}")
    blending = total_s - object_total
    lines.append(f"blending weights: source ~{SOURCE_BLENDING_SECONDS:.0f} s for "
                 f"{SOURCE_BLENDING_EXAMPLES} examples; ours {blending:.1f} s for "
                 f"{blending_examples} (the held-out models and the simulated occlusions)")
    lines.append("* not a row of the source's table")
    return "\n".join(lines)


def detection_time_table(runs: Mapping[str, MethodRun]) -> str:
    """Table 2.9: seconds per scene of each detection step, averaged over the scenes of the
    Challenge-like split, one column per recognizer configuration in ``runs``."""
    means = {name: run.mean_steps() for name, run in runs.items()}
    header = "".join(f" {name:>16s}" for name in means)
    lines = ["Table 2.9: detection on the Challenge-like split, average seconds per scene",
             f"{'testing step':36s} {'source':>8s}{header}"]
    shown = set()
    for step, seconds in SOURCE_TEST_SECONDS:
        shown.add(step)
        lines.append(f"{step:36s} {seconds:8.1f}"
                     + "".join(f" {m.get(step, 0.0):16.3f}" for m in means.values()))
    extra = sorted({s for m in means.values() for s in m} - shown)
    for step in extra:
        lines.append(f"{step + ' *':36s} {'-':>8s}"
                     + "".join(f" {m.get(step, 0.0):16.3f}" for m in means.values()))
    lines.append(f"{'Total':36s} {SOURCE_TEST_TOTAL:8.1f}"
                 + "".join(f" {sum(m.values()):16.3f}" for m in means.values()))
    lines.append(f"{'wall clock (mean)':36s} {'':8s}"
                 + "".join(f" {np.mean(r.seconds):16.3f}" for r in runs.values()))
    lines.append("* not a row of the source's table (blending is 'negligible' there)")
    return "\n".join(lines)
