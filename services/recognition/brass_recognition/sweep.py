"""Sweeping the recognizer's acceptance thresholds over a scene: every setting of a grid a
recognizer of its own, all sharing what does not depend on the thresholds.

The thresholds act inside detection (they decide which clusters are re-segmented and which
duplicates the consistency check keeps), so a sweep re-runs detection at every setting,
exactly; the expensive parts, segmenting the scene, scoring a cluster, refining a declared
pose, the observed depth's support of a pose, the share of its cluster a pose explains and
finding the pixels a set of accepted objects leaves unexplained, do not depend on the
thresholds and are remembered for the scene (``DECISION_ONLY`` names what may be swept), so
a re-run costs its decisions. The bench sweeps for its leave-one-scene-out choice
(Section 2.3.2), ``calibrate`` for the thresholds a library ships with.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .blending import WITH_META, WITHOUT_META
from .config import DECISION_ONLY, DetectionConfig
from .geometry import Plane
from .model import ModelLibrary
from .recognizer import ClusterScores, Detection, Recognizer, SceneArrays
from .segmentation import Table
from .timing import StepTimes
from .views import Camera

# the rules' colour ratio, and the ratio test's where there is no verification
COLOUR_RATIOS = (0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
NN_RATIOS = (1.0, 1.1, 1.25, 1.5, 1.75, 2.0, 2.5)
# the blending threshold's grid, in steps of the trained threshold's size around it: the
# grid comes from training alone, so no scene's detections shape it
BLEND_STEPS = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0)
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


class RememberingRecognizer(Recognizer):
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


class RecognizerSweep:
    """The recognizer in one configuration (``fixed``) and at every setting of its sweep
    (``swept``, in the order of ``spec.values``), all looking up ``memo``."""

    def __init__(self, library: ModelLibrary, config: DetectionConfig) -> None:
        self.spec = recognizer_sweep(library, config)
        remembered = set(self.spec.parameters) - DECISION_ONLY
        if remembered:
            raise ValueError(f"cannot sweep {sorted(remembered)}: segmentation, cluster "
                             f"scores, refined poses, their support and unexplained pixels "
                             f"are remembered across a sweep, and they may depend on it")
        self.memo: dict[Any, Any] = {}
        self.fixed = RememberingRecognizer(library, self.at(config, self.spec.fixed),
                                           self.memo)
        self.swept = [RememberingRecognizer(library, self.at(config, value), self.memo)
                      for value in self.spec.values]

    def at(self, config: DetectionConfig, setting: tuple[float, ...]) -> DetectionConfig:
        """``config`` with the swept thresholds at ``setting``."""
        return replace(config, **self.spec.settings(setting))  # type: ignore[arg-type]

    def detect(self, cloud: Any, times: StepTimes | None = None) -> list[Detection]:
        """The fixed setting's detections, a new scene: what was remembered is forgotten."""
        self.memo.clear()
        return self.fixed.detect(cloud, times)

    def sweep(self, cloud: Any) -> list[list[Detection]]:
        """Every setting's detections of ``cloud``: the scene ``detect`` saw last (what it
        remembered is reused), or a new one after a sweep, which forgets what it remembered."""
        found = [recognizer.detect(cloud) for recognizer in self.swept]
        self.memo.clear()
        return found
