"""Benchmark: the shared renderer (``brass_datasets.render``) on a textured tabletop of real
scans, against the bare Open3D ray cast it is built on (the baseline: depth only, no colour,
no instance ids, no normals), measured in the same run.

DESIGN.md measured ~13 ms for a 640×480 depth cast and ~55 ms for a textured 4-object scene.
The machine is shared, so times are medians over repeats.

    .venv/bin/python services/recognition/bench/render_speed.py [--repeats 20] [--objects 4]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import open3d as o3d
from brass_recognition.scenes_objects import LIBRARY_ORDER, load_scan

from brass_datasets.render import (
    Intrinsics,
    Lighting,
    Scene,
    TexturedMesh,
    kinect_depth_noise,
    look_at,
)


def median_ms(action: object, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        action()  # type: ignore[operator]
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--objects", type=int, default=4)
    args = parser.parse_args()
    scene = Scene()
    scene.add(TexturedMesh.plane(1.5, 1.5, TexturedMesh.chessboard()), np.eye(4))
    triangles = 2
    for i, label in enumerate(LIBRARY_ORDER[:args.objects]):
        obj = load_scan(label)
        pose = obj.table_from_object.copy()
        pose[0, 3] += 0.2 * i - 0.1 * args.objects
        scene.add(obj.mesh, pose)
        triangles += len(obj.mesh.triangles)
    camera = look_at([0, -0.8, 0.6], [0, 0, 0])
    light = Lighting((0.3, 0.2, -1.0))
    rng = np.random.default_rng(0)
    print(f"{args.objects} scans + table, {triangles} triangles, median of {args.repeats}")
    print(f"{'resolution':>10s} {'o3d depth ms':>12s} {'render ms':>9s} {'+noise ms':>9s}")
    for width in (320, 640):
        k = Intrinsics.kinect(width, width * 3 // 4)
        scene.render(k, camera, light)           # builds the BVH once
        raycaster = scene._scene()
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            o3d.core.Tensor(k.K), o3d.core.Tensor(np.linalg.inv(camera)), k.width, k.height)
        bare = median_ms(lambda: raycaster.cast_rays(rays), args.repeats)  # noqa: B023
        full = median_ms(lambda: scene.render(k, camera, light), args.repeats)  # noqa: B023
        depth = scene.render(k, camera, light).depth
        noisy = median_ms(lambda: kinect_depth_noise(depth, rng), args.repeats)  # noqa: B023
        print(f"{f'{k.width}x{k.height}':>10s} {bare:12.1f} {full:9.1f} {full + noisy:9.1f}")


if __name__ == "__main__":
    main()
