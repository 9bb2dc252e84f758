"""The methods the recognition bench runs, each with the acceptance thresholds it sweeps for
the leave-one-scene-out selection (Section 2.3.2): the FPFH baseline's ICP fitness, and the
recognizer's thresholds (``brass_recognition.sweep``: the colour ratio, the ratio test or,
with blending, the blending threshold and the colour ratio together, with the scene
consistency check's shares).

A method answers a scene twice: ``detect`` at its fixed setting (the run that is timed)
and then ``sweep`` at every setting of its grid. The baseline's threshold only drops
finished detections, so its sweep filters one permissive run. The recognizer re-runs
detection at every setting with what does not depend on the thresholds remembered for the
scene (``brass_recognition.sweep``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from brass_recognition import DetectionConfig, ModelLibrary, StepTimes
from brass_recognition.baseline_fpfh import BaselineConfig, FpfhBaseline
from brass_recognition.recognizer import Detection
from brass_recognition.scenes import TrainingView
from brass_recognition.sweep import RecognizerSweep, ThresholdSweep

from brass import PointCloud

Found = list[tuple[str, np.ndarray]]

# the baseline's ICP fitness grid
FITNESSES = (0.0, 0.3, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.8)


class BaselineMethod:
    """FPFH + RANSAC + ICP; with ``single`` only the best-scoring object (Table 2.3)."""

    def __init__(self, name: str, views: dict[str, list[TrainingView]], single: bool) -> None:
        self.name = name
        self.single = single
        fixed = 0.0 if single else BaselineConfig().accept_fitness
        self.sweep_spec = ThresholdSweep.around("accept_fitness", FITNESSES, fixed)
        # everything is kept, the thresholds are applied to the fitness afterwards: a label
        # is reported from its best cluster, which is the same cluster at any threshold
        self.baseline = FpfhBaseline.from_training_views(views, BaselineConfig(accept_fitness=0))
        self.steps: dict[str, float] | None = None
        self._last: list[Any] = []

    def detect(self, cloud: PointCloud) -> Found:
        found = self.baseline.detect(cloud)
        self._last = found[:1] if self.single else found
        return self._at(self.sweep_spec.fixed)

    def sweep(self, cloud: PointCloud) -> list[Found]:
        return [self._at(value) for value in self.sweep_spec.values]

    def _at(self, setting: tuple[float, ...]) -> Found:
        return [(d.label, d.pose) for d in self._last if d.score >= setting[0]]


class RecognizerMethod(RecognizerSweep):
    """The recognizer in one configuration; ``steps`` holds the stage times of the last
    fixed-threshold run (Table 2.9)."""

    def __init__(self, name: str, library: ModelLibrary, config: DetectionConfig) -> None:
        super().__init__(library, config)
        self.name = name
        self.sweep_spec = self.spec
        self.steps: dict[str, float] | None = None

    # the bench's methods answer labels and poses (Found), timed stage by stage
    def detect(self, cloud: PointCloud) -> Found:  # type: ignore[override]
        times = StepTimes()
        found = super().detect(cloud, times)
        self.steps = times.steps
        return _found(found)

    def sweep(self, cloud: PointCloud) -> list[Found]:  # type: ignore[override]
        return [_found(found) for found in super().sweep(cloud)]


def _found(detections: list[Detection]) -> Found:
    return [(d.label, np.asarray(d.pose)) for d in detections]
