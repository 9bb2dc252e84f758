"""One method on one split: its scores at the fixed setting and at every setting of its
sweep, the seconds and stage times of each scene, and the leave-one-scene-out result
(Section 2.3.2: scene i is scored at the setting that maximises F on the other scenes)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Protocol

import numpy as np
from brass_recognition.threshold_selection import DetectionCounts, leave_one_scene_out
from recognition_methods import Found, ThresholdSweep
from tqdm import tqdm

from brass import PointCloud
from brass_datasets.recognition_metrics import (
    RecognitionSummary,
    SceneScore,
    failed_scene,
    score_scene,
    summarize,
)


class Method(Protocol):
    name: str
    sweep_spec: ThresholdSweep
    steps: dict[str, float] | None

    def detect(self, cloud: PointCloud) -> Found: ...

    def sweep(self, cloud: PointCloud) -> list[Found]: ...


@dataclass
class MethodRun:
    method: str
    split: str
    sweep: ThresholdSweep
    scores: list[SceneScore] = field(default_factory=list)
    swept: list[list[SceneScore]] = field(default_factory=list)   # [scene][setting]
    seconds: list[float] = field(default_factory=list)
    cpu_seconds: list[float] = field(default_factory=list)   # the process's, all threads
    steps: list[dict[str, float]] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    cases: list[str] = field(default_factory=list)

    @property
    def summary(self) -> RecognitionSummary:
        return summarize(self.scores)

    @cached_property
    def loso_choices(self) -> list[int] | None:
        """Per scene, the index into ``sweep.values`` chosen on the other scenes; None with
        fewer than two scenes."""
        if len(self.swept) < 2:
            return None
        return leave_one_scene_out([[_counts(s) for s in row] for row in self.swept],
                                   self.sweep.shape)

    @property
    def loso_summary(self) -> RecognitionSummary | None:
        choices = self.loso_choices
        if choices is None:
            return None
        return summarize([row[c] for row, c in zip(self.swept, choices, strict=True)])

    @property
    def loso_mistakes(self) -> list[tuple[str, SceneScore]]:
        """The scenes the leave-one-scene-out choice gets wrong, with their scores (which
        objects were missed, which labels reported falsely)."""
        return [(case, row[c]) for case, row, c in
                zip(self.cases, self.swept, self.loso_choices or [], strict=False)
                if row[c].missed or row[c].false_labels]

    @property
    def loso_values(self) -> list[tuple[float, ...]]:
        return [self.sweep.values[c] for c in self.loso_choices or []]

    def mean_steps(self) -> dict[str, float]:
        """Seconds per stage averaged over the scenes (a stage a scene skipped counts 0)."""
        names = {name for steps in self.steps for name in steps}
        return {name: float(np.mean([s.get(name, 0.0) for s in self.steps]))
                for name in names} if self.steps else {}


def _counts(score: SceneScore) -> DetectionCounts:
    return DetectionCounts(score.true_positives, score.false_positives, score.false_negatives)


def run_method(method: Method, split: str, cases: list[Any], progress: bool) -> MethodRun:
    """Every scene at the fixed threshold (timed) and then over the sweep; a scene that
    raises counts all its objects as missed, at every threshold."""
    run = MethodRun(method.name, split, method.sweep_spec)
    width = len(method.sweep_spec.values)
    for case in tqdm(cases, desc=f"{method.name} on {split}", unit="scene",
                     disable=not progress, file=sys.stderr):
        run.cases.append(case.case)
        start, cpu = time.perf_counter(), time.process_time()
        try:
            found = method.detect(case.cloud)
            run.seconds.append(time.perf_counter() - start)
            run.cpu_seconds.append(time.process_time() - cpu)
            swept = method.sweep(case.cloud)
        except Exception as exc:  # a failed scene is scored, never dropped
            if len(run.seconds) == len(run.scores):
                run.seconds.append(time.perf_counter() - start)
                run.cpu_seconds.append(time.process_time() - cpu)
            run.scores.append(failed_scene(case.truth))
            run.swept.append([failed_scene(case.truth)] * width)
            run.errors.append(f"{case.case}: {type(exc).__name__}: {exc}")
            continue
        run.scores.append(_score(found, case.truth))
        run.swept.append([_score(f, case.truth) for f in swept])
        # the sweep re-runs detection with what the fixed run remembered: at the fixed setting
        # it must give the fixed run's answer (what may be swept without invalidating the
        # memo is checked when the method is made: DECISION_ONLY)
        again = run.swept[-1][method.sweep_spec.values.index(method.sweep_spec.fixed)]
        if _counts(again) != _counts(run.scores[-1]):
            spec = method.sweep_spec
            run.errors.append(f"{case.case}: the sweep at {spec.parameter} = "
                              f"{spec.describe(spec.fixed)} disagrees with the fixed run")
        if method.steps is not None:
            run.steps.append(dict(method.steps))
    return run


def _score(found: Found, truth: dict[str, Any]) -> SceneScore:
    return score_scene([label for label, _ in found], [pose for _, pose in found], truth)
