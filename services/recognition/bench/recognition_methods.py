"""The methods the recognition bench runs, each with the acceptance thresholds it sweeps for
the leave-one-scene-out selection (Section 2.3.2): the FPFH baseline's ICP fitness, and the
recognizer's colour ratio (rules), ratio test (no verification) or, with blending, the
blending threshold and the colour ratio together (the source's two thresholds); with
verification, the share of a declared object's model points that the scene consistency
check needs the observed depth to agree with, and the share of its cluster's points its
model must explain, are chosen with them.

A method answers a scene twice: ``detect`` at its fixed setting (the run that is timed)
and then ``sweep`` at every setting of its grid. The baseline's threshold only drops
finished detections, so its sweep filters one permissive run. The recognizer's thresholds
act inside detection (they decide which clusters are re-segmented and which duplicates the
consistency check keeps), so its sweep re-runs detection at every setting, exactly; the
expensive parts, segmenting the scene, scoring a cluster, refining a declared pose, the
observed depth's support of a pose, the share of its cluster a pose explains and finding
the pixels a set of accepted objects leaves unexplained, do not depend on the thresholds
and are remembered for the scene (``DECISION_ONLY`` names what may be swept), so a re-run
costs its decisions.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from brass_recognition import DetectionConfig, ModelLibrary, Recognizer, StepTimes
from brass_recognition.baseline_fpfh import BaselineConfig, FpfhBaseline
from brass_recognition.blending import WITH_META, WITHOUT_META
from brass_recognition.geometry import Plane
from brass_recognition.recognizer import ClusterScores, SceneArrays
from brass_recognition.scenes import TrainingView
from brass_recognition.segmentation import Table
from brass_recognition.views import Camera

from brass import PointCloud

Found = list[tuple[str, np.ndarray]]

COLOUR_RATIOS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
NN_RATIOS = (1.0, 1.1, 1.25, 1.5, 1.75, 2.0, 2.5)
FITNESSES = (0.0, 0.3, 0.4, 0.5, 0.55, 0.6, 0.65, 0.7, 0.8)
# the blending threshold's grid, in steps of the trained threshold's size around it: the
# grid comes from training alone, so no scene's detections shape it
BLEND_STEPS = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0)
# the parameters only declaring (Recognizer.decide) and the scene consistency check read:
# sweeping them leaves what the sweep remembers (segmentation, cluster scores, refined
# poses, a pose's support, the share of a cluster a pose explains, the unexplained pixels
# of a set of accepted objects) valid
DECISION_ONLY = frozenset({"blend_threshold", "ratio_color", "ratio_nn",
                           "consistency_min_fraction", "explained_min_fraction"})
# the colour ratio swept with it; at 0 a candidate passes with any colour query agreeing
BLEND_COLOUR_RATIOS = (0.0, 0.4, 0.5, 0.6, 0.7)
# the share of a declared object's visible model points the observed depth must agree
# with (the scene consistency check), swept with the colour ratio and blending threshold
CONSISTENCY_FRACTIONS = (0.5, 0.7, 0.9)
# the share of the declared object's cluster (where its model stands) that its model must
# explain; 0 is the check off
EXPLAINED_FRACTIONS = (0.0, 0.9)


@dataclass(frozen=True)
class ThresholdSweep:
    """The thresholds a method is swept over: their names, the settings (one value per
    name; ascending, the last name varying fastest) and the setting of the fixed run."""

    parameters: tuple[str, ...]
    values: tuple[tuple[float, ...], ...]
    fixed: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.values) != int(np.prod(self.shape)):
            raise ValueError(f"a sweep over {self.parameters} must hold every combination of "
                             f"its values ({' x '.join(map(str, self.shape))}), got "
                             f"{len(self.values)} settings")

    @classmethod
    def around(cls, parameter: str, grid: tuple[float, ...], fixed: float) -> ThresholdSweep:
        return cls((parameter,), tuple((v,) for v in sorted({*grid, fixed})), (fixed,))

    @classmethod
    def product(cls, first: ThresholdSweep, second: ThresholdSweep) -> ThresholdSweep:
        """Every setting of ``first`` with every setting of ``second``."""
        if set(first.parameters) & set(second.parameters):
            raise ValueError(f"a product sweep needs distinct parameters, got "
                             f"{first.parameters} and {second.parameters}")
        return cls(first.parameters + second.parameters,
                   tuple(a + b for a in first.values for b in second.values),
                   first.fixed + second.fixed)

    @property
    def shape(self) -> tuple[int, ...]:
        """The grid's size along each parameter (the settings are its points, flattened
        with the last parameter varying fastest)."""
        return tuple(len({v[i] for v in self.values}) for i in range(len(self.parameters)))

    @property
    def parameter(self) -> str:
        return ", ".join(self.parameters)

    def describe(self, setting: tuple[float, ...]) -> str:
        return ", ".join(f"{v:.3g}" for v in setting)

    def settings(self, setting: tuple[float, ...]) -> dict[str, float]:
        return dict(zip(self.parameters, setting, strict=True))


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


class _RememberingRecognizer(Recognizer):
    """A recognizer whose segmentation, cluster scores, refined poses, the observed depth's
    support of a pose, the share of a cluster a pose explains and unexplained pixels are
    looked up in ``memo`` (shared by the recognizers of one sweep, emptied per scene)
    before they are computed."""

    def __init__(self, library: ModelLibrary, config: DetectionConfig,
                 memo: dict[Any, Any]) -> None:
        super().__init__(library, config=config)
        self.memo = memo

    def segment(self, scene: SceneArrays) -> tuple[Table, list[np.ndarray]]:
        if "segments" not in self.memo:
            self.memo["segments"] = super().segment(scene)
        return self.memo["segments"]  # type: ignore[return-value]

    def score_cluster(self, rgb: np.ndarray, xyz: np.ndarray, mask: np.ndarray,
                      camera: Camera, exclude: frozenset[int] = frozenset(),
                      grid_offset: int = 0, times: StepTimes | None = None,
                      table: Plane | None = None) -> ClusterScores:
        key = (_mask_key(mask), exclude, grid_offset, table is None)
        if key not in self.memo:
            self.memo[key] = super().score_cluster(rgb, xyz, mask, camera, exclude,
                                                   grid_offset, times, table)
        return self.memo[key]

    def refine_pose(self, scene: SceneArrays, obj: int, pose: np.ndarray,
                    mask: np.ndarray) -> np.ndarray:
        key = ("refined", obj, pose.tobytes(), _mask_key(mask))
        if key not in self.memo:
            self.memo[key] = super().refine_pose(scene, obj, pose, mask)
        return self.memo[key]  # type: ignore[no-any-return]

    def supported(self, scene: SceneArrays, obj: int, pose: np.ndarray) -> float:
        key = ("supported", obj, pose.tobytes(), scene.table is None)
        if key not in self.memo:
            self.memo[key] = super().supported(scene, obj, pose)
        return self.memo[key]  # type: ignore[no-any-return]

    def explained(self, scene: SceneArrays, obj: int, pose: np.ndarray,
                  mask: np.ndarray) -> float:
        key = ("explained", obj, pose.tobytes(), _mask_key(mask), scene.table is None)
        if key not in self.memo:
            self.memo[key] = super().explained(scene, obj, pose, mask)
        return self.memo[key]  # type: ignore[no-any-return]

    def unexplained(self, scene: SceneArrays, accepted: list[Any],
                    min_points: int) -> list[np.ndarray]:
        key = ("unexplained", min_points, tuple((h.obj, h.pose.tobytes(), _mask_key(h.mask))
                                                for h in accepted))
        if key not in self.memo:
            self.memo[key] = super().unexplained(scene, accepted, min_points)
        return self.memo[key]  # type: ignore[no-any-return]


def _mask_key(mask: np.ndarray) -> tuple[Any, ...]:
    return (mask.shape, hashlib.blake2b(np.packbits(mask).tobytes()).digest())


def recognizer_sweep(library: ModelLibrary, config: DetectionConfig) -> ThresholdSweep:
    """What decides acceptance in ``config``: the blending threshold with the colour ratio,
    else the colour ratio check, each with the consistency check's agreeing and explained
    shares; else (no verification) the ratio test."""
    consistency = ThresholdSweep.product(
        ThresholdSweep.around("consistency_min_fraction", CONSISTENCY_FRACTIONS,
                              config.consistency_min_fraction),
        ThresholdSweep.around("explained_min_fraction", EXPLAINED_FRACTIONS,
                              config.explained_min_fraction))
    if not config.scene_consistency:     # nothing reads the shares: no grid of ties
        consistency = ThresholdSweep((), ((),), ())
    if config.blending:
        assert library.blending is not None
        key = WITH_META if config.metafeatures else WITHOUT_META
        trained = library.blending.thresholds[key]
        fixed = trained if config.blend_threshold is None else config.blend_threshold
        size = max(abs(trained), 0.1)
        # the source's two thresholds, chosen together: blending and the colour ratio
        return ThresholdSweep.product(ThresholdSweep.product(
            ThresholdSweep.around("blend_threshold",
                                  tuple(trained + size * s for s in BLEND_STEPS), fixed),
            ThresholdSweep.around("ratio_color", BLEND_COLOUR_RATIOS, config.ratio_color)),
            consistency)
    if config.verification:
        return ThresholdSweep.product(
            ThresholdSweep.around("ratio_color", COLOUR_RATIOS, config.ratio_color),
            consistency)
    return ThresholdSweep.around("ratio_nn", NN_RATIOS, config.ratio_nn)


class RecognizerMethod:
    """The recognizer in one configuration; ``steps`` holds the stage times of the last
    fixed-threshold run (Table 2.9)."""

    def __init__(self, name: str, library: ModelLibrary, config: DetectionConfig) -> None:
        self.name = name
        self.sweep_spec = recognizer_sweep(library, config)
        remembered = set(self.sweep_spec.parameters) - DECISION_ONLY
        if remembered:
            raise ValueError(f"cannot sweep {sorted(remembered)}: segmentation, cluster "
                             f"scores, refined poses, their support and unexplained pixels "
                             f"are remembered across a sweep, and they may depend on it")
        self.memo: dict[Any, Any] = {}
        self.fixed = _RememberingRecognizer(library, self._at(config, self.sweep_spec.fixed),
                                            self.memo)
        self.swept = [_RememberingRecognizer(library, self._at(config, value), self.memo)
                      for value in self.sweep_spec.values]
        self.steps: dict[str, float] | None = None

    def _at(self, config: DetectionConfig, setting: tuple[float, ...]) -> DetectionConfig:
        return replace(config, **self.sweep_spec.settings(setting))  # type: ignore[arg-type]

    def detect(self, cloud: PointCloud) -> Found:
        self.memo.clear()
        times = StepTimes()
        found = self.fixed.detect(cloud, times)
        self.steps = times.steps
        return [(d.label, np.asarray(d.pose)) for d in found]

    def sweep(self, cloud: PointCloud) -> list[Found]:
        found = [[(d.label, np.asarray(d.pose)) for d in recognizer.detect(cloud)]
                 for recognizer in self.swept]
        self.memo.clear()
        return found
