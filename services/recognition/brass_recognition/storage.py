"""Reading and writing a model library in the on-disk format of FORMAT.md. Arrays are
``.npy`` files read with ``allow_pickle=False``; search trees are rebuilt at load."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .config import FeatureConfig
from .errors import ModelLibraryError
from .model import (
    FORMAT,
    FORMAT_VERSION,
    LABEL,
    LIBRARY_FILE,
    MODALITIES,
    OBJECT_FILE,
    Blending,
    Calibration,
    FeatureModel,
    ModelLibrary,
    ObjectModel,
)

DESCRIPTOR_DIMS = {"sift": 128, "keypoint": 128, "color": 3}


def _write_json(path: Path, data: dict[str, Any]) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def save_library(library: ModelLibrary, directory: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    for obj in library.objects:
        save_object(obj, directory / obj.label)
    write_library_json(library, directory)
    return directory


def write_library_json(library: ModelLibrary, directory: Path) -> None:
    """The library's ``library.json`` alone (its objects' folders are left as they are)."""
    _write_json(directory / LIBRARY_FILE, {
        "format": FORMAT, "format_version": FORMAT_VERSION, "objects": library.labels,
        "features": library.features.to_json(),
        "blending": None if library.blending is None else library.blending.to_json(),
        "calibration": None if library.calibration is None else library.calibration.to_json(),
        "metadata": library.metadata})


def save_object(obj: ObjectModel, folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    np.save(folder / "mesh_vertices.npy", obj.mesh_vertices.astype(np.float32))
    np.save(folder / "mesh_triangles.npy", obj.mesh_triangles.astype(np.int32))
    np.save(folder / "cloud.npy", obj.cloud.astype(np.float32))
    for name, model in obj.features.items():
        np.save(folder / f"{name}_points.npy", model.points.astype(np.float32))
        np.save(folder / f"{name}_descriptors.npy", model.descriptors.astype(np.float32))
    _write_json(folder / OBJECT_FILE, {
        "label": obj.label, "surface_voxels": obj.surface_voxels, "diameter": obj.diameter,
        "counts": {name: len(model) for name, model in obj.features.items()},
        "metadata": obj.metadata})


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ModelLibraryError(f"{path}: missing; a model library needs {path.name}")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelLibraryError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ModelLibraryError(f"{path}: expected a JSON object")
    return data


def _read_array(path: Path, dtype: str, columns: int | None, rows: int | None = None
                ) -> np.ndarray:
    if not path.is_file():
        raise ModelLibraryError(f"{path}: missing")
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise ModelLibraryError(f"{path}: not a readable .npy array ({exc})") from None
    shape_ok = array.ndim == 2 and (columns is None or array.shape[1] == columns)
    if not shape_ok or array.dtype != np.dtype(dtype):
        raise ModelLibraryError(
            f"{path}: expected {dtype} (N, {columns if columns else 'D'}), got {array.dtype} "
            f"{array.shape}")
    if rows is not None and len(array) != rows:
        raise ModelLibraryError(f"{path}: expected {rows} rows, got {len(array)}")
    if array.dtype.kind == "f" and not np.isfinite(array).all():
        raise ModelLibraryError(f"{path}: holds NaN or infinite values")
    return array


def load_object(folder: Path, features: FeatureConfig) -> ObjectModel:
    meta = _read_json(folder / OBJECT_FILE)
    try:
        label, counts = str(meta["label"]), dict(meta["counts"])
        surface_voxels, diameter = int(meta["surface_voxels"]), float(meta["diameter"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelLibraryError(f"{folder / OBJECT_FILE}: missing or bad field {exc}") from None
    vertices = _read_array(folder / "mesh_vertices.npy", "float32", 3)
    triangles = _read_array(folder / "mesh_triangles.npy", "int32", 3)
    if triangles.size and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise ModelLibraryError(f"{folder / 'mesh_triangles.npy'}: vertex indices out of range")
    models = {}
    for name in MODALITIES:
        if name not in counts:
            continue
        dim = DESCRIPTOR_DIMS.get(name, features.shape_bins_r * features.shape_bins_theta)
        points = _read_array(folder / f"{name}_points.npy", "float32", 3, int(counts[name]))
        descriptors = _read_array(folder / f"{name}_descriptors.npy", "float32", dim,
                                  int(counts[name]))
        models[name] = FeatureModel(points, descriptors)
    if "sift" not in models or len(models["sift"]) < 3:
        raise ModelLibraryError(f"{folder / OBJECT_FILE}: the object has no SIFT model")
    return ObjectModel(label, vertices, triangles,
                       _read_array(folder / "cloud.npy", "float32", 3), models, surface_voxels,
                       diameter, dict(meta.get("metadata", {})))


def load_library(directory: Path,
                 progress: Callable[[float, str], None] | None = None) -> ModelLibrary:
    if not directory.is_dir():
        raise ModelLibraryError(f"{directory}: no such model library folder")
    meta = _read_json(directory / LIBRARY_FILE)
    if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
        raise ModelLibraryError(
            f"{directory / LIBRARY_FILE}: expected format {FORMAT!r} version {FORMAT_VERSION}, "
            f"got {meta.get('format')!r} version {meta.get('format_version')!r}")
    labels = meta.get("objects")
    if not isinstance(labels, list) or not labels:
        raise ModelLibraryError(f"{directory / LIBRARY_FILE}: lists no objects")
    features = FeatureConfig.from_json(dict(meta.get("features") or {}))
    objects = []
    for n, label in enumerate(labels):
        if not isinstance(label, str) or not LABEL.match(label):
            raise ModelLibraryError(f"{directory / LIBRARY_FILE}: bad object label {label!r}")
        objects.append(load_object(directory / label, features))
        if progress:
            progress((n + 1) / len(labels), f"loaded {label}")
    return ModelLibrary(objects, features, _entry(meta, "blending", Blending, directory),
                        dict(meta.get("metadata") or {}),
                        _entry(meta, "calibration", Calibration, directory))


def _entry(meta: dict[str, Any], name: str, kind: Any, directory: Path) -> Any:
    """``kind.from_json`` of ``meta[name]``, None where it is null or absent."""
    entry = meta.get(name)
    try:
        return None if entry is None else kind.from_json(entry)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ModelLibraryError(f"{directory / LIBRARY_FILE}: bad {name} entry ({exc})") \
            from None
