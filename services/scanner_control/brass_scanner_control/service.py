"""The Brass wrapper: ``brass/scanner_control`` drives the (simulated) BigBIRD rig and writes
its calibration and scans into a writable dataset in the BigBIRD/YCB layout.

Resources: ``scans`` (writable) holds ``calibration/`` and ``calibration.h5`` at its root and
one folder per scanned object; ``objects`` (read-only) holds the mesh folders the simulated
rig puts on its turntable (``<name>/textured.obj`` + texture). A real rig would replace the
simulated drivers and need no ``objects``. Scans checkpoint the dataset after every stop, so
a failed scan leaves its stops committed; a folder that exists is never scanned over.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from brass import (
    Conflict,
    DataResource,
    Int,
    Json,
    NotFound,
    Service,
    ServiceUnavailable,
    String,
    ValidationError,
    data_resource,
    input,
    output,
)

from .calibration import calibrate as run_calibration
from .calibration_capture import capture_calibration
from .capture import scan
from .chessboard import Board
from .depth_filter import FilterPreset
from .errors import (
    DeviceError,
    LayoutError,
    MissingViewError,
    PartialScanError,
    ScannerError,
)
from .layout import CALIBRATION, ObjectReader, ObjectWriter
from .model import ModelParams, build_model
from .sim import SimSettings, build_simulated_rig
from .sim.rig import CALIBRATION_BOARD, build_calibration_rig
from .store import ResourceFolder, relative_path

RIG_KEYS = {"seed", "canon_scale", "carmine_rgb_scale", "depth_scale", "cameras"}


@contextmanager
def _as_brass_errors() -> Iterator[None]:
    try:
        yield
    except PartialScanError as exc:
        raise Conflict(str(exc)) from None
    except MissingViewError as exc:
        raise NotFound(str(exc)) from None
    except DeviceError as exc:
        raise ServiceUnavailable(str(exc)) from None
    except (ScannerError, LayoutError) as exc:
        raise ValidationError(str(exc)) from None


def _settings(rig: Any, stops: int = 120) -> SimSettings:
    if rig is None:
        rig = {}
    if not isinstance(rig, dict) or not set(rig) <= RIG_KEYS:
        raise ValidationError(f"input 'rig': expected an object with keys among "
                              f"{sorted(RIG_KEYS)}, got {rig!r}")
    values = dict(rig)
    if "cameras" in values:
        values["cameras"] = tuple(values["cameras"])
    with _as_brass_errors():
        return SimSettings(stops=stops, **values)


def _resource(service: Service, name: str, what: str) -> DataResource:
    resource = service.data_resources.get(name)
    if resource is None:
        raise ValidationError(f"data resource {name!r} is not mapped; map it to {what}")
    return resource


@data_resource("scans", type="binary", writable=True,
               doc="BigBIRD/YCB layout: calibration/ and calibration.h5 at the root, one "
                   "folder per object")
@data_resource("objects", type="binary", writable=False,
               doc="mesh folders (<name>/textured.obj + texture) the simulated rig scans")
class ScannerControl(Service):
    """The BigBIRD scanner (chapter 4 of the source): calibrate, scan, build models."""

    version = "1.0.0"

    @input(Int, "placements")
    @input(Json, "rig")
    @output(Json, "report")
    def calibrate(self, placements: int, rig: Any) -> dict[str, Any]:
        """Capture ``placements`` calibration-board placements with every camera and solve
        the joint calibration; writes ``calibration/`` and ``calibration.h5`` into
        ``scans`` and answers the reprojection RMS per camera."""
        scans = _resource(self, "scans", "a writable dataset for the scans")
        settings = _settings(rig)
        store = ResourceFolder(scans)
        with _as_brass_errors():
            if store.exists("calibration"):
                raise PartialScanError(f"{store.describe('calibration')} exists; calibrate "
                                       "into a new dataset")
            sim, place_board, _ = build_calibration_rig(settings, placements)
            capture_calibration(sim.rig, store, placements, place_board,
                                lambda f, m: self.progress(0.6 * f, m))
            self.progress(0.6, "joint calibration")
            result = run_calibration(store, Board(CALIBRATION_BOARD.inner,
                                                  CALIBRATION_BOARD.square_m))
            ObjectWriter(store).calibration(result.calibration)
        return {"cameras": {name: {"views": r.views, "missed": r.missed,
                                   "rms_zhang_px": r.rms_zhang_px,
                                   "rms_joint_px": r.rms_final_px}
                            for name, r in result.cameras.items()},
                "iterations": result.iterations}

    @input(String, "name")
    @input(Int, "stops")
    @input(Json, "rig")
    @output(Json, "timing")
    def scan_object(self, name: str, stops: int, rig: Any) -> dict[str, Any]:
        """Scan the object ``name`` (a mesh folder of ``objects`` on the simulated turntable)
        at ``stops`` turntable stops into ``scans/<name>/``; answers the timing report
        (Table 4.1) of the virtual clock."""
        scans = _resource(self, "scans", "a writable dataset for the scans")
        objects = _resource(self, "objects", "a dataset of mesh folders")
        settings = _settings(rig, stops)
        with _as_brass_errors():
            folder = relative_path(name, "input 'name'")
            if not scans.exists(CALIBRATION):
                raise LayoutError(f"{scans.dataset}: has no {CALIBRATION}; call calibrate "
                                  "with this dataset first")
            if not objects.exists(folder):
                raise MissingViewError(f"{objects.dataset}: has no mesh folder {folder!r}")
            sim = build_simulated_rig(settings, objects.get_file_path_for(folder))
            store = ResourceFolder(scans, folder)
            writer = ObjectWriter(store)
            with scans.open(CALIBRATION, "rb") as f:
                calibration = f.read()
            report = scan(sim.rig, writer, settings.stops, settings.timings,
                          lambda f, m: self.progress(f, m))
            store.write_bytes(CALIBRATION, calibration)
        return report.to_json()

    @input(String, "path")
    @input(String, "depth_filter")
    @output(Json, "model")
    def build_model(self, path: str, depth_filter: str) -> dict[str, Any]:
        """Build the model of the scanned object at ``path`` in ``scans`` (Section 4.3):
        poses, per-view clouds, merged cloud, Poisson mesh and masks. ``depth_filter`` is
        ``source`` (3x3) or ``ycb`` (7x7, 0.1 m)."""
        scans = _resource(self, "scans", "the dataset holding the scan")
        try:
            preset = FilterPreset(depth_filter or "source")
        except ValueError:
            raise ValidationError(f"input 'depth_filter': expected 'source' or 'ycb', got "
                                  f"{depth_filter!r}") from None
        with _as_brass_errors():
            folder = relative_path(path, "input 'path'")
            store = ResourceFolder(scans, folder)
            if not store.listdir(""):
                raise MissingViewError(f"{store.describe('.')}: no scan at {folder!r}")
            result = build_model(ObjectReader(store), ObjectWriter(store),
                                 ModelParams(filter_rule=preset.rule),
                                 lambda f, m: self.progress(f, m))
        return {"views": result.views, "points": len(result.points),
                "vertices": len(result.vertices), "triangles": len(result.triangles),
                "stages_s": result.stages}
