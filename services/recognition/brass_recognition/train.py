"""``python -m brass_recognition.train``: render turntable training views of object mesh
folders and write a model library (FORMAT.md) ready to push as a dataset's ``objects/``,
calibrated (``calibrate``) on tabletop scenes rendered from the same meshes."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .errors import ModelLibraryError, RecognitionInputError
from .scenes_objects import OBJECTS_ROOT, library_labels


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m brass_recognition.train",
        description="Train instance-recognition object models from textured mesh folders "
                    "(rendered on a virtual turntable) into a model library folder; push its "
                    "parent with `brass dataset push` and map it as candidate_objects.")
    parser.add_argument("out", type=Path, help="library folder to write (e.g. models/objects)")
    parser.add_argument("labels", nargs="*", help="object folder names (default: the "
                        "benchmark's default library)")
    parser.add_argument("--objects-root", type=Path, default=OBJECTS_ROOT,
                        help=f"folder of object mesh folders ({OBJECTS_ROOT})")
    parser.add_argument("--views", type=int, default=36, help="turntable views per object (36)")
    parser.add_argument("--resolution", type=int, default=1,
                        help="pixel stride of the dense features: 1 is every pixel (1)")
    parser.add_argument("--blending-examples", type=int, default=1000,
                        help="simulated occlusions to train blending on; 0 turns it off (1000)")
    parser.add_argument("--calibration-scenes", type=int, default=8,
                        help="scenes per kind (without and with imposters) rendered from the "
                             "same meshes to choose the library's decision thresholds on "
                             "(brass_recognition.calibrate); 0 keeps the learned ones (8)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from tqdm import tqdm

    from .calibrate import CALIBRATION_SEED, calibrate_on_rendered, describe
    from .scenes import render_training_views
    from .scenes_dataset import SPLITS, SplitConfig
    from .storage import write_library_json
    from .training import train_library

    args = _parser().parse_args(argv)
    if args.calibration_scenes < 0:
        print(f"error: --calibration-scenes must be 0 or more, got {args.calibration_scenes}",
              file=sys.stderr)
        return 2
    labels = args.labels or library_labels()
    started = time.perf_counter()
    try:
        with tqdm(total=100, unit="%", desc="train", file=sys.stderr,
                  disable=args.quiet) as bar:
            def show(fraction: float, message: str) -> None:
                bar.n = round(fraction * 100)
                bar.set_postfix_str(message[:40], refresh=True)

            views = {}
            for n, label in enumerate(labels):
                views[label] = render_training_views(args.objects_root / label, args.views)
                show(0.3 * (n + 1) / len(labels), f"rendered {label}")
            library = train_library(views, args.out, resolution=args.resolution,
                                    blending_examples=args.blending_examples,
                                    progress=lambda f, m: show(0.3 + 0.7 * f, m))
        if args.calibration_scenes:       # rendering the scenes and sweeping them: own bars
            library.calibration = calibrate_on_rendered(library, [
                SplitConfig(split=split, scenes=args.calibration_scenes, seed=CALIBRATION_SEED,
                            labels=tuple(labels), objects_root=args.objects_root)
                for split in SPLITS], progress=not args.quiet)
            write_library_json(library, args.out)
    except (RecognitionInputError, ModelLibraryError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"trained {len(labels)} objects into {args.out} in "
          f"{time.perf_counter() - started:.0f} s")
    if library.calibration is not None:
        print(describe(library.calibration))
    return 0

if __name__ == "__main__":
    sys.exit(main())
