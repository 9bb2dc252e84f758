"""Synthetic data for instance recognition from real textured meshes (Section 2.4 of the
source, whose Willow and Challenge data were Kinect captures).

- *Training views*: one object alone on a turntable, seen from one elevation all the way
  round, like the source's Willow training data (``render_training_views``).
- *Test scenes*: 1-8 objects resting on a table, with occlusion, Kinect-like depth noise and
  quantisation, changed lighting, intrinsics, camera height and distance; the ``willow``
  split also places imposters, the ``challenge`` split does not (``scenes_layout``).
- A split written as a benchmark dataset (contract 10 of DESIGN.md) by ``scenes_dataset``;
  ``python -m brass_recognition.scenes --help`` does that from the command line.

Which scans form the library and which are imposters is set in ``scenes_objects``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brass_datasets.render import (
    Intrinsics,
    Lighting,
    Scene,
    TexturedMesh,
    backproject,
    kinect_depth_noise,
    look_at,
)

from .scenes_objects import DEFAULT_LIBRARY_SIZE, OBJECTS_ROOT, load_scan

TURNTABLE_ID = 1000          # instance id of the turntable in training renders
OBJECT_ID = 0


@dataclass(frozen=True)
class TrainingView:
    """One labelled view of one object on the turntable."""

    rgb: np.ndarray                    # (H, W, 3) uint8
    points: np.ndarray                 # (H, W, 3) float32, camera frame, NaN = no depth
    intrinsics: Intrinsics
    camera_from_object: np.ndarray     # 4×4: the object's pose in the camera frame
    mask: np.ndarray                   # (H, W) bool: pixels showing the object

    # The names the recognition library's own view type uses.
    @property
    def xyz(self) -> np.ndarray:
        return self.points

    @property
    def camera(self) -> Intrinsics:
        return self.intrinsics

    @property
    def object_from_camera(self) -> np.ndarray:
        return np.asarray(np.linalg.inv(self.camera_from_object))


def _turntable() -> TexturedMesh:
    rng = np.random.default_rng(7)
    texture = (rng.normal(150, 6, (64, 64, 1)).clip(0, 255) * np.ones(3)).astype(np.uint8)
    return TexturedMesh.plane(0.6, 0.6, texture)


def render_training_views(object_dir: Path | str, n_views: int = 36,
                          intrinsics: Intrinsics | None = None, elevation_deg: float = 30.0,
                          distance: float = 0.7, seed: int = 0, noise: bool = True,
                          ) -> list[TrainingView]:
    """``n_views`` views of the object in ``object_dir`` turning once round on a turntable,
    seen from ``elevation_deg`` above the turntable at ``distance`` metres from its centre.

    The object rests on its most stable face (``scenes_objects.resting_pose``); the camera
    looks at the middle of the object's height. With ``noise`` the depth gets the Kinect
    model of ``brass_datasets.render.kinect_depth_noise`` (seeded by ``seed``).
    """
    if n_views < 1:
        raise ValueError(f"n_views must be at least 1, got {n_views}")
    if not 0 < elevation_deg < 90:
        raise ValueError(f"elevation_deg must be in (0, 90), got {elevation_deg}")
    if not distance > 0:
        raise ValueError(f"distance must be positive, got {distance}")
    path = Path(object_dir)
    obj = load_scan(path.name, path.parent)
    k = intrinsics or Intrinsics.kinect()
    rng = np.random.default_rng(seed)
    elevation = np.radians(elevation_deg)
    target = np.array([0.0, 0.0, obj.height / 2])
    eye = target + distance * np.array([np.cos(elevation), 0.0, np.sin(elevation)])
    world_from_camera = look_at(eye, target)
    camera_from_world = np.linalg.inv(world_from_camera)
    light = Lighting((-0.3, 0.2, -1.0), ambient=0.4, diffuse=0.6)
    views = []
    for i in range(n_views):
        yaw = 2 * np.pi * i / n_views
        world_from_object = _yaw(yaw) @ obj.table_from_object
        scene = Scene()
        scene.add(obj.mesh, world_from_object, OBJECT_ID)
        scene.add(_turntable(), np.eye(4), TURNTABLE_ID)
        out = scene.render(k, world_from_camera, light)
        depth = kinect_depth_noise(out.depth, rng, focal=k.fx) if noise else out.depth
        views.append(TrainingView(out.rgb, backproject(depth, k), k,
                                  camera_from_world @ world_from_object,
                                  out.instance == OBJECT_ID))
    return views


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    pose = np.eye(4)
    pose[:2, :2] = [[c, -s], [s, c]]
    return pose


def main(argv: Sequence[str] | None = None) -> int:
    from .scenes_dataset import SPLITS, SplitConfig, write_split

    parser = argparse.ArgumentParser(
        prog="python -m brass_recognition.scenes",
        description="Generate a split of the synthetic tabletop recognition benchmark as a "
                    "benchmark dataset folder (cases/<id>/inputs.msgpack + truth.json).")
    parser.add_argument("split", choices=sorted(SPLITS), help="willow: with imposters; "
                        "challenge: library objects only")
    parser.add_argument("out", type=Path, help="folder to write the dataset into")
    parser.add_argument("--scenes", type=int, default=50, help="number of scenes (50)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (0)")
    parser.add_argument("--library-size", type=int, default=DEFAULT_LIBRARY_SIZE,
                        help=f"objects in the library ({DEFAULT_LIBRARY_SIZE}; up to 35)")
    parser.add_argument("--width", type=int, default=640, help="image width, 4:3 (640)")
    parser.add_argument("--min-objects", type=int, default=1)
    parser.add_argument("--max-objects", type=int, default=8)
    parser.add_argument("--objects-root", type=Path, default=OBJECTS_ROOT,
                        help=f"folder of object mesh folders ({OBJECTS_ROOT})")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        config = SplitConfig(split=args.split, scenes=args.scenes, seed=args.seed,
                             library_size=args.library_size, width=args.width,
                             min_objects=args.min_objects, max_objects=args.max_objects,
                             objects_root=args.objects_root)
        written = write_split(args.out, config, progress=not args.quiet)
    except (ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {written} scenes of the {args.split} split to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
