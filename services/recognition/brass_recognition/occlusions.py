"""Simulated occlusions of training views: the examples the blending SVM is trained on
(Section 2.2.4.3). Models are trained on every other view and examples are cut from the
views in between, so no example is scored against descriptors of its own image."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .blending import Example
from .config import DetectionConfig, TrainingConfig
from .errors import RecognitionInputError
from .geometry import Plane
from .recognizer import Recognizer
from .segmentation import cluster_pixels, find_table, object_pixels

IMPOSTER_FRACTION = 0.3


def _object_mask(view: Any, config: DetectionConfig, rng: np.random.Generator) -> np.ndarray:
    mask = getattr(view, "mask", None)
    if mask is not None:
        return np.asarray(mask, bool) & np.isfinite(view.xyz).all(axis=2)
    table = find_table(view.xyz, None, config, rng)
    masks = cluster_pixels(view.xyz, object_pixels(view.xyz, table, config), config, 20)
    return max(masks, key=lambda m: m.sum()) if masks else np.zeros(view.xyz.shape[:2], bool)


def _turntable(view: Any, config: DetectionConfig, rng: np.random.Generator) -> Plane | None:
    """The plane the object stands on in the view (for resting poses), if one is found."""
    try:
        return find_table(view.xyz, None, config, rng).plane
    except RecognitionInputError:
        return None


def _occlude(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``mask`` cut by a random half-plane that keeps at least half of it."""
    rows, cols = np.nonzero(mask)
    angle = rng.uniform(0, 2 * np.pi)
    side = np.cos(angle) * cols + np.sin(angle) * rows
    cut = np.quantile(side, rng.uniform(0.0, 0.5))
    keep = side >= cut
    out = np.zeros_like(mask)
    out[rows[keep], cols[keep]] = True
    return out


def simulated_examples(library: Any, objects: Mapping[str, Sequence[Any]], count: int,
                       seed: int = 0,
                       progress: Callable[[float, str], None] | None = None,
                       training: TrainingConfig | None = None) -> list[Example]:
    from .training import train_library

    held_out = train_library({label: views[0::2] for label, views in objects.items()},
                             config=training or TrainingConfig())
    config = DetectionConfig(blending=False)
    recognizer = Recognizer(held_out, config=config)
    rng = np.random.default_rng(seed)
    labels = held_out.labels
    queries = {label: views[1::2] or views for label, views in objects.items()}
    masks: dict[tuple[str, int], np.ndarray] = {}
    tables: dict[tuple[str, int], Plane | None] = {}
    examples = []
    for n in range(count):
        truth = int(rng.integers(len(labels)))
        label = labels[truth]
        view_index = int(rng.integers(len(queries[label])))
        view = queries[label][view_index]
        if (label, view_index) not in masks:
            masks[label, view_index] = _object_mask(view, config, rng)
            tables[label, view_index] = _turntable(view, config, rng)
        mask = _occlude(masks[label, view_index], rng) if masks[label, view_index].sum() else None
        if mask is None or mask.sum() < 20:
            continue
        gain = rng.uniform(0.7, 1.3)
        rgb = np.clip(view.rgb.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        imposter = rng.random() < IMPOSTER_FRACTION
        scores = recognizer.score_cluster(
            rgb, view.xyz, mask, view.camera, frozenset({truth}) if imposter else frozenset(),
            grid_offset=int(rng.integers(config.query_stride_px)),
            table=tables[label, view_index])
        examples.append(Example(scores.evidence, None if imposter else truth))
        if progress and (n + 1) % 50 == 0:
            progress((n + 1) / count, f"{n + 1} simulated occlusions")
    return examples
