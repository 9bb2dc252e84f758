"""Object models and the model library, in memory and on disk (FORMAT.md).

An ``ObjectModel`` holds one object's mesh, merged cloud and one ``FeatureModel`` per
modality (``sift``, ``color``, ``shape``, ``keypoint``): 3-D points in the object frame
with a descriptor each. A ``ModelLibrary`` holds the objects, the learned blending weights
and the search structures built from them at load: one approximate nearest-neighbour index
over the SIFT descriptors of every object (FLANN k-d forest) and a 3-D k-d tree per feature
model for the radius searches of pose verification.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .config import DECISION_ONLY, DetectionConfig, FeatureConfig
from .errors import ModelLibraryError
from .threshold_selection import DetectionCounts

FORMAT = "brass-recognition-models"
FORMAT_VERSION = 2
LIBRARY_FILE = "library.json"
OBJECT_FILE = "model.json"
MODALITIES = ("sift", "color", "shape", "keypoint")
LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


@dataclass
class FeatureModel:
    """Descriptors ``descriptors`` (N, D) float32 at object-frame points ``points`` (N, 3)."""

    points: np.ndarray
    descriptors: np.ndarray
    _tree: cKDTree | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def tree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.points if len(self.points) else np.zeros((1, 3)))
        return self._tree


@dataclass
class ObjectModel:
    label: str
    mesh_vertices: np.ndarray        # (V, 3) float32, object frame
    mesh_triangles: np.ndarray       # (T, 3) int32
    cloud: np.ndarray                # (P, 3) float32 merged, cleaned training cloud
    features: dict[str, FeatureModel]
    surface_voxels: int              # 0.5 cm voxels on the object's surface
    diameter: float
    metadata: dict[str, Any] = field(default_factory=dict)
    _cloud_tree: cKDTree | None = field(default=None, repr=False)

    def feature(self, modality: str) -> FeatureModel:
        return self.features[modality]

    @property
    def cloud_tree(self) -> cKDTree:
        """A 3-D k-d tree of ``cloud``, built on first use."""
        if self._cloud_tree is None:
            self._cloud_tree = cKDTree(self.cloud if len(self.cloud) else np.zeros((1, 3)))
        return self._cloud_tree


@dataclass
class Blending:
    """Ranking-SVM weights over metafeature x score products (Section 2.2.4.3) and the
    imposter threshold on the blended score; one set with metafeatures, one without."""

    weights: dict[str, list[float]]
    thresholds: dict[str, float]
    examples: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"weights": self.weights, "thresholds": self.thresholds,
                "examples": self.examples}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Blending:
        return cls({k: list(map(float, v)) for k, v in data["weights"].items()},
                   {k: float(v) for k, v in data["thresholds"].items()},
                   int(data.get("examples", 0)))


@dataclass(frozen=True)
class Calibration:
    """Decision thresholds chosen on labelled scenes (``python -m brass_recognition.calibrate``):
    the ``DetectionConfig`` fields in ``settings`` replace the defaults a recognizer of the
    library starts from. ``scenes`` is how many scenes chose them, ``chosen`` and ``default``
    the true positives, false positives and misses pooled over those scenes at the chosen and
    at the uncalibrated settings."""

    settings: dict[str, float]
    scenes: int
    chosen: DetectionCounts
    default: DetectionCounts

    def to_json(self) -> dict[str, Any]:
        return {"settings": self.settings, "scenes": self.scenes,
                "chosen": asdict(self.chosen), "default": asdict(self.default)}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Calibration:
        settings = {str(k): float(v) for k, v in data["settings"].items()}
        unknown = sorted(set(settings) - DECISION_ONLY)
        if unknown:
            raise ValueError(f"settings {unknown} are not among the thresholds a calibration "
                             f"chooses ({', '.join(sorted(DECISION_ONLY))})")
        return cls(settings, int(data["scenes"]), _counts(data["chosen"]),
                   _counts(data["default"]))


def _counts(data: dict[str, Any]) -> DetectionCounts:
    return DetectionCounts(**{f.name: int(data[f.name]) for f in fields(DetectionCounts)})


class SiftIndex:
    """Approximate nearest neighbours of query SIFT descriptors over every object's dense
    (or keypoint) SIFT model at once."""

    def __init__(self, objects: list[ObjectModel], modality: str) -> None:
        parts = [o.features[modality].descriptors for o in objects]
        self.owner = np.concatenate([np.full(len(p), i, np.int32) for i, p in
                                     enumerate(parts)]) if parts else np.zeros(0, np.int32)
        self.row = np.concatenate([np.arange(len(p), dtype=np.int64) for p in parts]) \
            if parts else np.zeros(0, np.int64)
        data = np.ascontiguousarray(np.concatenate(parts) if parts else
                                    np.zeros((0, 128), np.float32))
        self.size = len(data)
        self._data = data
        # the k-d forest is randomised: seed OpenCV's generator so detections do not depend
        # on what else the process drew from it
        cv2.setRNGSeed(0)
        self._index = cv2.flann_Index(  # type: ignore[attr-defined]
            data, {"algorithm": 1, "trees": 4}) if len(data) else None

    def search(self, queries: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Indices (N, k) into the concatenated models and L2 distances (N, k)."""
        k = max(1, min(k, self.size))
        if self._index is None or len(queries) == 0:
            return np.zeros((len(queries), k), np.int64), np.full((len(queries), k), np.inf)
        index, dist2 = self._index.knnSearch(np.ascontiguousarray(queries, np.float32), k,
                                             params={"checks": 64})
        return index.astype(np.int64), np.sqrt(np.maximum(dist2, 0.0))


class ModelLibrary:
    """The trained objects a recognizer knows, with blending weights and search indices."""

    def __init__(self, objects: list[ObjectModel], features: FeatureConfig,
                 blending: Blending | None = None, metadata: dict[str, Any] | None = None,
                 calibration: Calibration | None = None):
        if not objects:
            raise ModelLibraryError("the model library holds no objects")
        self.objects = objects
        self.features = features
        self.blending = blending
        self.metadata = metadata or {}
        self.calibration = calibration
        self._indices: dict[str, SiftIndex] = {}

    @property
    def labels(self) -> list[str]:
        return [o.label for o in self.objects]

    def index(self, modality: str = "sift") -> SiftIndex:
        if modality not in self._indices:
            self._indices[modality] = SiftIndex(self.objects, modality)
        return self._indices[modality]

    def subset(self, labels: list[str]) -> ModelLibrary:
        chosen = [o for o in self.objects if o.label in set(labels)]
        return ModelLibrary(chosen, self.features, self.blending, dict(self.metadata),
                            self.calibration)

    def default_config(self, calibrated: bool = True) -> DetectionConfig:
        """What a recognizer of this library detects with unless told otherwise: blending
        when the library has learned weights, at its calibrated thresholds if it has them
        (and ``calibrated``)."""
        config = DetectionConfig(blending=self.blending is not None)
        if self.calibration is None or not calibrated:
            return config
        return replace(config, **self.calibration.settings)  # type: ignore[arg-type]

    def save(self, directory: Path | str) -> Path:
        from .storage import save_library
        return save_library(self, Path(directory))

    @classmethod
    def load(cls, directory: Path | str,
             progress: Callable[[float, str], None] | None = None) -> ModelLibrary:
        from .storage import load_library
        return load_library(Path(directory), progress)
