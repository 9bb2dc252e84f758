"""Training of Section 2.2.2-2.2.3: per object, a mesh from the merged training clouds and
dense SIFT, colour and shape feature models registered to it, each voxel-downsampled at
0.5 cm view by view (so the dense descriptors of all views are never held at once); plus the
sparse SIFT keypoint model used for the comparisons of Section 2.3.5."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from .config import FeatureConfig, TrainingConfig
from .errors import RecognitionInputError
from .features import (
    DenseSift,
    cell_pixels,
    color_of,
    edge_points,
    gray_of,
    keypoint_pixels,
    shape_context,
)
from .geometry import invert, transform, voxel_count, voxel_groups
from .meshing import MeshProjector, largest_cluster, merge_views, poisson_mesh, remove_table
from .model import FeatureModel, ModelLibrary, ObjectModel
from .views import ViewLike

Progress = Callable[[float, str], None]


@dataclass
class Timings:
    """Seconds per training step (Table 2.8)."""

    steps: dict[str, float] = field(default_factory=dict)

    def add(self, step: str, seconds: float) -> None:
        self.steps[step] = self.steps.get(step, 0.0) + seconds


class _Clock:
    def __init__(self, timings: Timings) -> None:
        self.timings = timings
        self.last = time.perf_counter()

    def lap(self, step: str) -> None:
        now = time.perf_counter()
        self.timings.add(step, now - self.last)
        self.last = now


@dataclass(frozen=True)
class ViewFeatures:
    """One view's descriptors, already voxel-downsampled in the object frame."""

    models: dict[str, tuple[np.ndarray, np.ndarray]]


def _downsample(points: np.ndarray, descriptors: np.ndarray, leaf: float,
                renormalise: bool) -> tuple[np.ndarray, np.ndarray]:
    if len(points) == 0:
        return points.astype(np.float32), descriptors.astype(np.float32)
    groups = voxel_groups(points, leaf)
    mean_desc = groups.mean(descriptors)
    if renormalise:
        mean_desc /= np.maximum(np.linalg.norm(mean_desc, axis=1, keepdims=True), 1e-9)
    return groups.mean(points), mean_desc


def _crop(mask: np.ndarray, margin: int) -> tuple[slice, slice]:
    rows, cols = np.nonzero(mask)
    h, w = mask.shape
    return (slice(max(0, rows.min() - margin), min(h, rows.max() + margin + 1)),
            slice(max(0, cols.min() - margin), min(w, cols.max() + margin + 1)))


def masked_crop(rgb: np.ndarray, mask: np.ndarray, border_px: int
                ) -> tuple[np.ndarray, tuple[slice, slice]]:
    """The colour image cut to ``mask`` grown by ``border_px`` (the source's 15 px buffer),
    black outside it."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * border_px + 1,) * 2)
    grown = cv2.dilate(mask.astype(np.uint8), kernel) > 0
    window = _crop(grown, 24)
    crop = rgb[window].copy()
    crop[~grown[window]] = 0
    return crop, window


def view_features(view: ViewLike, hits: np.ndarray, config: TrainingConfig,
                  timings: Timings) -> ViewFeatures:
    clock = _Clock(timings)
    features = config.features
    on_mesh = np.isfinite(hits).all(axis=2)
    if on_mesh.sum() < 10:
        return ViewFeatures({})
    crop, window = masked_crop(view.rgb, on_mesh, config.mask_border_px)
    mask = on_mesh[window]
    points = hits[window]
    depth = transform(invert(view.object_from_camera), points.reshape(-1, 3)
                      )[:, 2].reshape(mask.shape)
    rows, cols = np.nonzero(mask)
    s = config.pixel_stride
    grid = (rows % s == 0) & (cols % s == 0)
    rows, cols = rows[grid], cols[grid]
    gray = gray_of(crop)
    sift = DenseSift(gray)
    fx = view.camera.fx
    descriptors, energy = sift.describe(rows, cols, cell_pixels(depth[rows, cols], fx, features))
    textured = energy >= features.sift_min_contrast
    models = {"sift": _downsample(points[rows[textured], cols[textured]], descriptors[textured],
                                  config.voxel_m, True)}
    clock.lap("Feature extraction, SIFT")
    models["color"] = _downsample(points[rows, cols], color_of(crop[rows, cols], features),
                                  config.voxel_m, False)
    clock.lap("Feature extraction, color")
    edges = edge_points(gray, mask, features.shape_edge_step_px)
    shape = shape_context(edges.rows, edges.cols, depth[edges.rows, edges.cols], fx, features)
    models["shape"] = (points[edges.rows, edges.cols].astype(np.float32), shape)
    clock.lap("Feature extraction, shape")
    k_rows, k_cols = keypoint_pixels(gray, mask)
    k_desc, _ = sift.describe(k_rows, k_cols,
                                     cell_pixels(depth[k_rows, k_cols], fx, features))
    models["keypoint"] = (points[k_rows, k_cols].astype(np.float32), k_desc)
    # the sparse models of Section 2.3.5 are extra: Table 2.8's SIFT row is the dense one
    clock.lap("Feature extraction, SIFT keypoints")
    return ViewFeatures(models)


def _stack(parts: list[tuple[np.ndarray, np.ndarray]], dim: int) -> FeatureModel:
    if not parts:
        return FeatureModel(np.zeros((0, 3), np.float32), np.zeros((0, dim), np.float32))
    return FeatureModel(np.concatenate([p for p, _ in parts]).astype(np.float32),
                        np.concatenate([d for _, d in parts]).astype(np.float32))


def train_object(label: str, views: Sequence[ViewLike], *,
                 config: TrainingConfig | None = None,
                 timings: Timings | None = None) -> ObjectModel:
    """One object's model from its labelled training views."""
    config = config or TrainingConfig()
    timings = timings if timings is not None else Timings()
    if not views:
        raise RecognitionInputError(f"object {label!r}: no training views")
    clock = _Clock(timings)
    rng = np.random.default_rng(0)
    above, support = remove_table(merge_views(views, config), config, rng)
    cloud = largest_cluster(above, config)
    clock.lap("Extracting + merging clouds")
    vertices, triangles = poisson_mesh(cloud, config)
    projector = MeshProjector(vertices, triangles)
    clock.lap("Mesh construction")
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {
        "sift": [], "color": [], "shape": [], "keypoint": []}
    for view in views:
        hits = projector.hits(view.camera, view.object_from_camera)
        clock.lap("Mesh construction")
        for name, part in view_features(view, hits, config, timings).models.items():
            parts[name].append(part)
        clock.last = time.perf_counter()
    f = config.features
    dims = {"sift": 128, "keypoint": 128, "color": 3,
            "shape": f.shape_bins_r * f.shape_bins_theta}
    models = {name: _stack(p, dims[name]) for name, p in parts.items()}
    if len(models["sift"]) < 3:
        raise RecognitionInputError(
            f"object {label!r}: fewer than 3 textured SIFT features in {len(views)} views")
    for model in models.values():
        _ = model.tree
    extent = cloud.points.max(axis=0) - cloud.points.min(axis=0)
    obj = ObjectModel(label, vertices, triangles, cloud.points.astype(np.float32), models,
                      voxel_count(cloud.points, config.voxel_m), float(np.linalg.norm(extent)),
                      {"views": len(views), "pixel_stride": config.pixel_stride,
                       **({} if support is None else {"support_plane": [
                           *map(float, support.normal), float(support.offset)]})})
    clock.lap("Model + k-d tree construction")
    return obj


def train_library(objects: Mapping[str, Sequence[ViewLike]], out_dir: Path | str | None = None, *,
                  resolution: int = 1, progress: Progress | None = None,
                  blending_examples: int = 0, config: TrainingConfig | None = None,
                  timings: dict[str, Timings] | None = None) -> ModelLibrary:
    """Train every object (and, with ``blending_examples`` > 0, the blending SVM on that
    many simulated occlusions); saved to ``out_dir`` when given."""
    config = (config or TrainingConfig()).with_resolution(resolution)
    models = []
    for n, (label, views) in enumerate(sorted(objects.items())):
        per_object = Timings()
        models.append(train_object(label, views, config=config, timings=per_object))
        if timings is not None:
            timings[label] = per_object
        if progress:
            progress((n + 1) / (len(objects) + (1 if blending_examples else 0)),
                     f"trained {label}")
    library = ModelLibrary(models, config.features)
    if blending_examples:
        from .blending import train_blending
        library.blending = train_blending(library, objects, blending_examples,
                                          training=config)
        if progress:
            progress(1.0, "trained blending")
    if out_dir is not None:
        library.save(out_dir)
    return library


def default_features() -> FeatureConfig:
    return FeatureConfig()
