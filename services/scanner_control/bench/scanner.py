"""Benchmark of brass/scanner_control on simulated scans of real meshes (chapter 4).

  calibration   joint calibration from rendered images (detected corners) and from the true
                corners with 0.1 px noise: reprojection RMS per camera, camera-centre errors
  capture       the timing report of a scan (virtual clock) next to Table 4.1
  equalisation  plane equalisation time for 120 poses (source: < 0.1 s)
  model         model generation from every view with the stage breakdown, and the mesh
                vs the true one (Chamfer, F@2mm, F@5mm) with the calibration estimated
                above, against three baselines from the same run: raw solvePnP poses without
                plane equalisation, the true calibration, and the true calibration with the
                unseen underside left to Poisson alone (no contact face on the turntable)

  .venv/bin/python services/scanner_control/bench/scanner.py --stops 120 --objects plastic_apple
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from brass_scanner_control.calibration import calibrate, detect
from brass_scanner_control.calibration_capture import capture_calibration
from brass_scanner_control.capture import scan
from brass_scanner_control.chessboard import Board
from brass_scanner_control.layout import ObjectReader, ObjectWriter
from brass_scanner_control.metrics import sample_surface, surface_score
from brass_scanner_control.model import ModelParams, build_model
from brass_scanner_control.plane_equalize import plane_equalize
from brass_scanner_control.sim import SimSettings, build_simulated_rig
from brass_scanner_control.sim.geometry import truth_calibration
from brass_scanner_control.sim.rig import CALIBRATION_BOARD, build_calibration_rig, on_table
from brass_scanner_control.store import LocalFolder
from tqdm import tqdm

from brass_datasets.render import TexturedMesh

OBJECTS = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "objects"
BOARD = Board(CALIBRATION_BOARD.inner, CALIBRATION_BOARD.square_m)


def bar(desc: str, quiet: bool) -> tqdm:
    return tqdm(total=1.0, desc=desc, file=sys.stderr, disable=quiet,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}")


def progress_to(b: tqdm):
    def update(fraction: float, message: str) -> None:
        b.n = fraction
        b.set_postfix_str(message, refresh=True)
    return update


def centre(H: np.ndarray) -> np.ndarray:
    return -H[:3, :3].T @ H[:3, 3]


def true_corner_views(views, sim, poses, noise_px: float, seed: int = 0):
    """``views`` with each detected board's corners replaced by the true projection plus
    Gaussian noise (same visibility)."""
    rng = np.random.default_rng(seed)
    obj = CALIBRATION_BOARD.object_points()
    for cam, seen in views.corners.items():
        truth = sim.truth.cameras[cam]
        for k in seen:
            H = np.linalg.inv(truth.world_from_camera) @ poses[k]
            p = obj @ H[:3, :3].T + H[:3, 3]
            uv = (p @ truth.intrinsics.K.T)
            seen[k] = uv[:, :2] / uv[:, 2:] + rng.normal(0, noise_px, (len(obj), 2))
    return views


def calibration_bench(settings: SimSettings, placements: int, folder: Path, quiet: bool):
    sim, place_board, poses = build_calibration_rig(settings, placements)
    b = bar("calibration capture", quiet)
    t0 = time.perf_counter()
    capture_calibration(sim.rig, LocalFolder(folder), placements, place_board, progress_to(b))
    b.close()
    capture_s = time.perf_counter() - t0
    results = {}
    for label, noise in (("detected", None), ("true+0.1px", 0.1)):
        views = detect(LocalFolder(folder), BOARD)
        if noise is not None:
            views = true_corner_views(views, sim, poses, noise)
        t0 = time.perf_counter()
        zhang = calibrate(LocalFolder(folder), BOARD, joint=False, views=views)
        results[label, "Zhang+PnP"] = (zhang, time.perf_counter() - t0)
        views = detect(LocalFolder(folder), BOARD)
        if noise is not None:
            views = true_corner_views(views, sim, poses, noise)
        t0 = time.perf_counter()
        joint = calibrate(LocalFolder(folder), BOARD, views=views, max_iterations=100)
        results[label, "joint"] = (joint, time.perf_counter() - t0)
    print(f"\n## Calibration ({placements} placements, {len(settings.cameras)} mounts, "
          f"capture {capture_s:.0f} s)\n")
    print("Reprojection RMS (px) per camera; target <= 0.3 px at 0.1 px corner noise\n")
    header = "| camera | views | " + " | ".join(f"{a} {b}" for a, b in results) + " |"
    print(header)
    print("|" + "---|" * (2 + len(results)))
    first = results["detected", "joint"][0]
    for cam in sorted(first.cameras):
        row = [f"{r.cameras[cam].rms_final_px:.3f}" for r, _ in results.values()]
        print(f"| {cam} | {first.cameras[cam].views} | " + " | ".join(row) + " |")
    print("\nCamera-centre error vs truth (mm); target <= 2 mm\n")
    print(header.replace("| views ", ""))
    print("|" + "---|" * (1 + len(results)))
    for cam in sorted(first.cameras):
        row = []
        for r, _ in results.values():
            cal = r.calibration
            if cam.endswith("_ir"):
                H = cal.depth[cam[:-3]].H_ir_from_ref
            else:
                H = cal.cameras[cam].H_from_ref
            error = np.linalg.norm(centre(H) - centre(sim.truth.H_from_ref(cam)))
            row.append(f"{1000 * error:.2f}")
        print(f"| {cam} | " + " | ".join(row) + " |")
    print("\n| solve | seconds | iterations |\n|---|---|---|")
    for (a, b_), (r, secs) in results.items():
        print(f"| {a} {b_} | {secs:.1f} | {r.iterations} |")
    return results["detected", "joint"][0].calibration


def equalisation_bench() -> None:
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation
    R = np.stack([(Rotation.from_rotvec(rng.normal(0, 0.01, 3)) *
                   Rotation.from_euler("z", 3 * k, degrees=True)).as_matrix()
                  for k in range(120)])
    t = np.stack([[0.15 * np.cos(np.radians(3 * k)), 0.15 * np.sin(np.radians(3 * k)), 0.8]
                  for k in range(120)]) + rng.normal(0, 0.002, (120, 3))
    times = []
    for _ in range(50):
        t0 = time.perf_counter()
        plane_equalize(R, t)
        times.append(time.perf_counter() - t0)
    print("\n## Plane equalisation, 120 poses\n")
    print("| measured median (ms) | target (ms) | source |\n|---|---|---|")
    print(f"| {1000 * np.median(times):.2f} | < 10 | < 100 ms |")


def model_bench(name: str, settings: SimSettings, calibration, folder: Path,
                quiet: bool) -> None:
    mesh = TexturedMesh.from_folder(OBJECTS / name)
    sim = build_simulated_rig(settings, mesh)
    writer = ObjectWriter(LocalFolder(folder))
    b = bar(f"scan {name}", quiet)
    t0 = time.perf_counter()
    report = scan(sim.rig, writer, settings.stops, settings.timings, progress_to(b))
    b.close()
    scan_s = time.perf_counter() - t0
    print(f"\n## Capture timing: {name}, {settings.stops} stops x {len(settings.cameras)} "
          f"mounts (virtual clock; rendering took {scan_s:.0f} s of wall time)\n")
    print("```\n" + report.table() + "\n```")
    print(f"within 5% of the critical path: {abs(report.total / report.bound - 1) < 0.05}; "
          f"below the serial sum: {report.total < report.serial}; "
          f"interfering depth frames: {sim.world.interference_frames}")
    truth_points = sample_surface(mesh.transformed(on_table(mesh)), mesh.triangles, 100_000)
    rows = []
    truth = truth_calibration(sim.truth)
    for label, cal, equalize, closed in (
            ("estimated calibration, plane equalised", calibration, True, True),
            ("estimated calibration, raw solvePnP poses", calibration, False, True),
            ("true calibration, plane equalised", truth, True, True),
            ("true calibration, plane equalised, underside left open", truth, True, False)):
        writer.calibration(cal)
        b = bar(f"model {name} ({label})", quiet)
        params = ModelParams(equalize=equalize, masks=equalize and cal is calibration)
        if not closed:
            params.underside = None
        result = build_model(ObjectReader(LocalFolder(folder)),
                             writer if params.masks else None, params, progress_to(b))
        b.close()
        pose0 = ObjectReader(LocalFolder(folder)).table_pose(0) if params.masks else None
        H0 = (pose0.H_table_from_ref if pose0 is not None
              else result.table.poses[0].H_table_from_ref)
        T = sim.truth.cameras["NP5"].world_from_camera @ np.linalg.inv(H0)
        vertices = result.vertices @ T[:3, :3].T + T[:3, 3]
        score = surface_score(sample_surface(vertices, result.triangles, 100_000),
                              truth_points)
        rows.append((label, score, result))
    print(f"\n## Model generation: {name}, {rows[0][2].views} views\n")
    print("| stage | seconds |\n|---|---|")
    for stage, secs in rows[0][2].stages.items():
        print(f"| {stage} | {secs:.1f} |")
    print(f"| **total** (target < 180 s for 600 views) | "
          f"{sum(rows[0][2].stages.values()):.1f} |")
    print("\n| model | Chamfer (mm) | accuracy (mm) | completeness (mm) | F@2mm | F@5mm |")
    print("|---|---|---|---|---|---|")
    for label, s, _ in rows:
        print(f"| {label} | {1000 * s.chamfer_m:.2f} | {1000 * s.accuracy_m:.2f} | "
              f"{1000 * s.completeness_m:.2f} | {s.fscore[0.002]:.3f} | "
              f"{s.fscore[0.005]:.3f} |")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=__doc__.split("\n\n", 1)[1])
    parser.add_argument("--stops", type=int, default=120, help="turntable stops per object")
    parser.add_argument("--placements", type=int, default=12, help="calibration placements")
    parser.add_argument("--objects", nargs="+", default=["plastic_apple"],
                        help="mesh folders under shared/data/objects")
    parser.add_argument("--canon-scale", type=float, default=0.25,
                        help="Canon resolution factor (1 = 4272x2848)")
    parser.add_argument("--carmine-rgb-scale", type=float, default=0.5,
                        help="Carmine colour resolution factor (1 = 1280x1024)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    settings = SimSettings(stops=args.stops, canon_scale=args.canon_scale,
                           carmine_rgb_scale=args.carmine_rgb_scale, seed=args.seed)
    print(f"# brass/scanner_control benchmark\n\nsettings: {settings.stops} stops, Canon x"
          f"{settings.canon_scale}, Carmine colour x{settings.carmine_rgb_scale}, depth "
          f"640x480, 5 mounts, seed {settings.seed}")
    with tempfile.TemporaryDirectory(prefix="scanner-bench-") as tmp:
        equalisation_bench()
        calibration = calibration_bench(settings, args.placements, Path(tmp) / "rig",
                                        args.quiet)
        for name in args.objects:
            model_bench(name, settings, calibration, Path(tmp) / name, args.quiet)


if __name__ == "__main__":
    main()
