"""The objects of the recognition benchmark: which real scans form the library, which are
imposters, and each object's resting pose, size and model points.

The library and imposters (a choice, not a measurement):

- ``LIBRARY_ORDER`` lists the 35 real scans of ``shared/data/objects/``; an *n*-object library
  is its first *n* entries. The order interleaves strongly textured packages, fruit, tools
  and nearly untextured things, so that small libraries (5, 10, 20) mix easy and hard
  objects the way the whole set does.
- The default library is the first 30 (``DEFAULT_LIBRARY_SIZE``); the last five scans
  (one cup, one marker, one fruit, one package, one tool) are then *imposters*: real objects
  of the same kinds that the recognizer has never seen. With a 35-object library no real scan
  is left over and the imposters are procedural objects only (``scenes_imposters``), which
  are used in every Willow-like split as well.

An object's frame is its mesh's frame. Its *resting pose* is trimesh's most probable stable
pose of the convex hull, shifted so that the object stands on z = 0 centred on the z axis;
the turntable and the tables of the test scenes use the same resting face.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from brass_datasets.render import TexturedMesh

#: The real textured scans (``<label>/textured.obj`` folders): ``BRASS_OBJECT_SCANS``, else the
#: ``shared/data/objects`` folder beside the repository's checkout.
OBJECTS_ROOT = Path(os.environ.get("BRASS_OBJECT_SCANS")
                    or Path(__file__).resolve().parents[3].parent / "shared" / "data" / "objects")

LIBRARY_ORDER: tuple[str, ...] = (
    "shampoo", "plastic_banana", "stapler_1", "blue_cup", "large_marker",
    "poker_1", "plastic_apple", "scissors", "book_holder_1", "glue_1",
    "remote_controller_1", "plastic_lemon", "large_clamp", "green_cup", "black_marker",
    "suger_1", "plastic_orange", "flat_screwdriver", "plate_holder", "conditioner",
    "soap", "plastic_pear", "phillips_screwdriver", "spoon", "correction_fluid",
    "medium_clamp", "book_holder_2", "blue_marker", "knife", "fork",
    # held out as imposters when the library has the default 30 objects
    "orange_cup", "small_marker", "plastic_plum", "repellent", "mini_claw_hammer_1",
)
DEFAULT_LIBRARY_SIZE = 30

#: The YCB-derived scans (CC BY 4.0, B. Calli et al., "The YCB Object and Model Set"): the
#: only ones whose renders may ship inside the product, with that attribution. The others
#: are OCRTOC scans with no stated licence, used from shared/data/ only.
SHIPPABLE: tuple[str, ...] = (
    "fork", "spoon", "knife", "scissors", "large_marker", "flat_screwdriver",
    "phillips_screwdriver", "large_clamp", "medium_clamp", "plastic_apple", "plastic_banana",
    "plastic_lemon", "plastic_orange", "plastic_pear", "plastic_plum",
)


def library_labels(size: int = DEFAULT_LIBRARY_SIZE) -> list[str]:
    if not 1 <= size <= len(LIBRARY_ORDER):
        raise ValueError(f"library size must be 1..{len(LIBRARY_ORDER)}, got {size}")
    return list(LIBRARY_ORDER[:size])


def imposter_scans(size: int = DEFAULT_LIBRARY_SIZE) -> list[str]:
    """The real scans left out of an ``size``-object library."""
    return list(LIBRARY_ORDER[size:])


@dataclass(frozen=True)
class SceneObject:
    """A mesh with what placing it on a table needs (all in metres)."""

    label: str
    mesh: TexturedMesh
    table_from_object: np.ndarray      # resting pose: stands on z = 0, centred on the z axis
    footprint_radius: float            # of the rested object around the z axis
    height: float
    diameter: float                    # largest distance between two of its vertices
    model_points: np.ndarray           # (K, 3) surface samples in the object frame


def resting_pose(mesh: TexturedMesh, index: int = 0) -> tuple[np.ndarray, float]:
    """The ``index``-th most probable stable pose (table_from_object) and its
    probability."""
    hull = trimesh.Trimesh(mesh.vertices, mesh.triangles, process=False).convex_hull
    transforms, probabilities = trimesh.poses.compute_stable_poses(hull)
    order = np.argsort(-np.asarray(probabilities))
    pick = int(order[min(index, len(order) - 1)])
    pose = np.asarray(transforms[pick], np.float64).copy()
    rested = mesh.transformed(pose)
    low, high = rested.min(axis=0), rested.max(axis=0)
    pose[:3, 3] -= [(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, low[2]]
    return pose, float(probabilities[pick])


def _diameter(vertices: np.ndarray) -> float:
    hull = trimesh.Trimesh(vertices, process=False).convex_hull.vertices
    gaps = np.linalg.norm(hull[:, None] - hull[None], axis=-1)
    return float(gaps.max())


def surface_samples(mesh: TexturedMesh, count: int, seed: int = 0) -> np.ndarray:
    solid = trimesh.Trimesh(mesh.vertices, mesh.triangles, process=False)
    points, _ = trimesh.sample.sample_surface(solid, count, seed=seed)
    return np.asarray(points, np.float64)


def scene_object(label: str, mesh: TexturedMesh, model_points: int = 256) -> SceneObject:
    pose, _ = resting_pose(mesh)
    rested = mesh.transformed(pose)
    return SceneObject(label, mesh, pose, float(np.linalg.norm(rested[:, :2], axis=1).max()),
                       float(rested[:, 2].max()), _diameter(mesh.vertices),
                       surface_samples(mesh, model_points))


@functools.lru_cache(maxsize=64)
def load_scan(label: str, root: Path = OBJECTS_ROOT) -> SceneObject:
    """A real scan by its label (its folder name), cached per process."""
    folder = Path(root) / label
    if not folder.is_dir():
        known = sorted(p.name for p in Path(root).iterdir()) if Path(root).is_dir() else []
        raise FileNotFoundError(f"object {label!r}: no folder {folder} (objects under "
                                f"{root}: {known[:40]})")
    return scene_object(label, TexturedMesh.from_folder(folder))
