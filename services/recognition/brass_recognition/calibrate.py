"""``python -m brass_recognition.calibrate``: choose the decision thresholds a model library
detects with on labelled scenes, and store them in its ``library.json`` (FORMAT.md).

Training learns the blending threshold on simulated occlusions of the training views, and
those score higher than scenes do (partial and undersegmented clusters, fewer queries), while
on scenes the scene consistency check also rejects what the threshold would have: the learned
threshold costs scenes recall. Calibration sweeps the thresholds the bench chooses
leave-one-scene-out (``brass_recognition.sweep``: the blending threshold and colour ratio,
with the consistency check's shares) over scenes with ground truth (split folders written by
``python -m brass_recognition.scenes``, or any folder in their format) and keeps the setting
with the highest F-score pooled over them; a recognizer of the library then starts from it
(``ModelLibrary.default_config``). The scenes that chose the thresholds cannot also measure
them: ``--check`` scores the uncalibrated and the calibrated settings on other scenes.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import ModelLibraryError, RecognitionInputError
from .model import Calibration, ModelLibrary
from .storage import write_library_json
from .sweep import RecognizerSweep, ThresholdSweep
from .threshold_selection import DetectionCounts, pooled_choice, precision_recall_f, total

# the seed of the scenes a library is calibrated on when they are rendered for it (training,
# the bundled library); benchmark splits are drawn with seed 0 unless told otherwise
CALIBRATION_SEED = 1

if TYPE_CHECKING:
    from brass_datasets.recognition_metrics import SceneScore

    from .scenes_dataset import Case, SplitConfig


@dataclass
class SweptScenes:
    """Every scene's counts at every setting of ``spec`` and the scenes that raised (their
    objects counted as missed at every setting, never dropped)."""

    spec: ThresholdSweep
    counts: list[list[DetectionCounts]]
    errors: list[str]

    def pooled(self, setting: tuple[float, ...]) -> DetectionCounts:
        """The counts summed over the scenes at ``setting``."""
        column = self.spec.values.index(setting)
        return total(row[column] for row in self.counts)


def sweep_scenes(library: ModelLibrary, cases: Sequence[Case], progress: bool = False,
                 desc: str = "sweep") -> SweptScenes:
    """Detect each case at every setting of the sweep of the library's uncalibrated
    configuration."""
    from tqdm import tqdm

    from brass_datasets.recognition_metrics import failed_scene, score_scene

    sweep = RecognizerSweep(library, library.default_config(calibrated=False))
    swept = SweptScenes(sweep.spec, [], [])
    known = set(library.labels)
    for case in tqdm(cases, desc=desc, unit="scene", disable=not progress, file=sys.stderr):
        truth = case.truth
        strangers = sorted(set(truth.get("labels", [])) - known)
        if strangers:
            raise RecognitionInputError(
                f"scene {case.case}: objects {strangers} are not in the model library "
                f"({len(known)} objects); calibrate on scenes of the library's objects")
        try:
            found = sweep.sweep(case.cloud)
        except RecognitionInputError as exc:
            sweep.memo.clear()
            swept.errors.append(f"{case.case}: {exc}")
            swept.counts.append([_counts(failed_scene(truth))] * len(sweep.spec.values))
            continue
        swept.counts.append([_counts(score_scene([d.label for d in f], [d.pose for d in f],
                                                 truth)) for f in found])
    return swept


def _counts(score: SceneScore) -> DetectionCounts:
    return DetectionCounts(score.true_positives, score.false_positives, score.false_negatives)


def calibrate(library: ModelLibrary, swept: SweptScenes) -> Calibration:
    """The setting of ``swept`` (``sweep_scenes`` of the library) with the highest pooled
    F-score, as a calibration of ``library``."""
    if not swept.counts:
        raise RecognitionInputError("scenes: none to calibrate on")
    spec = swept.spec
    chosen = spec.values[pooled_choice(swept.counts, spec.shape)]
    return Calibration(spec.settings(chosen), len(swept.counts), swept.pooled(chosen),
                       swept.pooled(spec.fixed))


def calibrate_on_rendered(library: ModelLibrary, configs: Sequence[SplitConfig],
                          progress: bool = False) -> Calibration:
    """Calibrate ``library`` on scenes rendered as ``configs`` say (of its objects, with a
    seed that no benchmark of them uses), in a scratch folder removed afterwards."""
    from .scenes_dataset import read_cases, write_split

    with tempfile.TemporaryDirectory(prefix="brass-calibration-") as scratch:
        cases = []
        for n, config in enumerate(configs):
            folder = Path(scratch) / f"{n}_{config.split}"
            write_split(folder, config, progress=progress)
            cases += read_cases(folder)
        return calibrate(library, sweep_scenes(library, cases, progress, "calibrate"))


def describe(calibration: Calibration) -> str:
    """The chosen setting, and the scenes' counts uncalibrated and calibrated."""
    chosen = ", ".join(f"{k} {v:.3g}" for k, v in calibration.settings.items())
    return "\n".join([f"chosen on {calibration.scenes} scenes: {chosen}",
                      _row("uncalibrated, these scenes", calibration.default),
                      _row("calibrated, these scenes", calibration.chosen)])


def _row(name: str, counts: DetectionCounts) -> str:
    p, r, f = precision_recall_f(counts)
    return f"  {name:28s} P {p:.3f}  R {r:.3f}  F {f:.3f}  ({counts.true_positives} found, " \
           f"{counts.false_positives} false, {counts.false_negatives} missed)"


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m brass_recognition.calibrate",
        description="Choose a model library's decision thresholds (blending threshold, colour "
                    "ratio, scene consistency shares) on labelled scenes and store them in its "
                    "library.json; recognizers of the library then detect with them.")
    parser.add_argument("models", type=Path, help="model library folder (library.json)")
    parser.add_argument("scenes", type=Path, nargs="+", metavar="SPLIT",
                        help="scene split folders with ground truth (cases/*/truth.json), "
                             "pooled; of the library's objects, with or without imposters")
    parser.add_argument("--check", type=Path, nargs="+", default=[], metavar="SPLIT",
                        help="other split folders to score the uncalibrated and the "
                             "calibrated thresholds on, each on its own")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the choice, leave library.json as it is")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        library = ModelLibrary.load(args.models)
        cases = [c for folder in args.scenes for c in _read(folder)]
        swept = sweep_scenes(library, cases, not args.quiet, "calibrate")
        calibration = calibrate(library, swept)
        checked = [(folder, sweep_scenes(library, _read(folder), not args.quiet,
                                         f"check {folder.name}")) for folder in args.check]
    except (RecognitionInputError, ModelLibraryError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for error in swept.errors + [e for _, other in checked for e in other.errors]:
        print(f"warning: {error} (its objects count as missed)", file=sys.stderr)
    print(describe(calibration))
    for folder, other in checked:
        setting = tuple(calibration.settings[p] for p in other.spec.parameters)
        print(f"on the {len(other.counts)} scenes of {folder}:")
        print(_row("uncalibrated", other.pooled(other.spec.fixed)))
        print(_row("calibrated", other.pooled(setting)))
    if not args.dry_run:
        library.calibration = calibration
        write_library_json(library, args.models)
        print(f"wrote {args.models / 'library.json'}")
    return 0


def _read(folder: Path) -> list[Case]:
    from .scenes_dataset import CASES_FOLDER, read_cases

    if not (folder / CASES_FOLDER).is_dir():
        raise RecognitionInputError(f"scenes {folder}: no {CASES_FOLDER}/ folder (expected a "
                                    f"split folder written by python -m "
                                    f"brass_recognition.scenes)")
    return read_cases(folder)


if __name__ == "__main__":
    raise SystemExit(main())
