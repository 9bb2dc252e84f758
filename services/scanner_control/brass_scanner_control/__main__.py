"""``python -m brass_scanner_control``: run the simulated rig and the model stages on local
folders (the service does the same inside a data resource)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from .calibration import calibrate
from .calibration_capture import capture_calibration
from .capture import scan
from .chessboard import Board
from .depth_filter import FilterPreset
from .errors import ScannerError
from .layout import CALIBRATION, ObjectReader, ObjectWriter
from .model import ModelParams, build_model
from .sim import SimSettings, build_simulated_rig
from .sim.rig import CALIBRATION_BOARD, build_calibration_rig
from .store import LocalFolder


def _bar(desc: str) -> tuple[tqdm, object]:
    bar = tqdm(total=1.0, desc=desc, file=sys.stderr,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed} {postfix}")

    def update(fraction: float, message: str) -> None:
        bar.n = fraction
        bar.set_postfix_str(message, refresh=True)
    return bar, update


def _settings(args: argparse.Namespace, stops: int = 120) -> SimSettings:
    return SimSettings(stops=stops, canon_scale=args.canon_scale,
                       carmine_rgb_scale=args.carmine_rgb_scale, seed=args.seed)


def _calibrate(args: argparse.Namespace) -> None:
    sim, place_board, _ = build_calibration_rig(_settings(args), args.placements)
    store = LocalFolder(args.folder)
    bar, update = _bar("capture")
    capture_calibration(sim.rig, store, args.placements, place_board, update)  # type: ignore
    bar.close()
    result = calibrate(store, Board(CALIBRATION_BOARD.inner, CALIBRATION_BOARD.square_m))
    ObjectWriter(store).calibration(result.calibration)
    print(result.table())


def _scan(args: argparse.Namespace) -> None:
    settings = _settings(args, args.stops)
    sim = build_simulated_rig(settings, args.mesh)
    store = LocalFolder(args.folder)
    bar, update = _bar("scan")
    report = scan(sim.rig, ObjectWriter(store), settings.stops, settings.timings,
                  update)  # type: ignore[arg-type]
    bar.close()
    if args.calibration:
        store.write_bytes(CALIBRATION, Path(args.calibration).read_bytes())
    print(report.table())


def _model(args: argparse.Namespace) -> None:
    store = LocalFolder(args.folder)
    bar, update = _bar("model")
    result = build_model(ObjectReader(store), ObjectWriter(store),
                         ModelParams(filter_rule=FilterPreset(args.depth_filter).rule),
                         update)  # type: ignore[arg-type]
    bar.close()
    print(result.stage_table())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m brass_scanner_control",
                                     description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, helptext in (("calibrate", "capture calibration images and calibrate"),
                           ("scan", "scan a mesh folder on the simulated turntable"),
                           ("model", "build the model of a scanned object folder")):
        p = sub.add_parser(name, help=helptext, description=helptext)
        p.add_argument("folder", type=Path, help="the (object or rig) folder to write")
        if name != "model":
            p.add_argument("--seed", type=int, default=0, help="simulated rig seed")
            p.add_argument("--canon-scale", type=float, default=0.25)
            p.add_argument("--carmine-rgb-scale", type=float, default=0.5)
    sub.choices["calibrate"].add_argument("--placements", type=int, default=12)
    sub.choices["scan"].add_argument("--mesh", type=Path, required=True,
                                     help="mesh folder (textured.obj + texture)")
    sub.choices["scan"].add_argument("--stops", type=int, default=120)
    sub.choices["scan"].add_argument("--calibration", type=Path,
                                     help="calibration.h5 to copy into the object folder")
    sub.choices["model"].add_argument("--depth-filter", choices=["source", "ycb"],
                                      default="source")
    args = parser.parse_args(argv)
    try:
        {"calibrate": _calibrate, "scan": _scan, "model": _model}[args.command](args)
    except ScannerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
