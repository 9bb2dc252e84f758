"""Capture orchestration on the simulated rig: the Section 4.1.2 schedule, its timing report
against the critical-path bound, IR emitters never overlapping, the BigBIRD file names, a
checkpoint per stop, and a partial scan never overwritten."""

from __future__ import annotations

import numpy as np
import pytest
from brass_scanner_control.capture import scan
from brass_scanner_control.errors import DeviceError, PartialScanError, ScanInputError
from brass_scanner_control.layout import ObjectReader, ObjectWriter
from brass_scanner_control.sim import build_simulated_rig
from brass_scanner_control.store import LocalFolder
from brass_scanner_control.timing import DeviceTimings
from scanner_fixtures import small_settings

from brass_datasets.render import TexturedMesh


class CountingFolder(LocalFolder):
    def __init__(self, root) -> None:
        super().__init__(root)
        self.checkpoints: list[list[str]] = []

    def checkpoint(self) -> None:
        self.checkpoints.append(self.listdir(""))


def box() -> TexturedMesh:
    return TexturedMesh.box((0.06, 0.06, 0.1), (200, 60, 40))


def test_a_scan_meets_the_critical_path_bound_and_writes_the_layout(tmp_path):
    settings = small_settings()
    sim = build_simulated_rig(settings, box())
    store = CountingFolder(tmp_path / "obj")
    report = scan(sim.rig, ObjectWriter(store), settings.stops, settings.timings)

    assert report.total == pytest.approx(report.bound, rel=0.05)
    assert report.total < report.serial
    assert report.mean_step("depth") == pytest.approx(2 * settings.timings.depth_cycle)
    assert report.mean_step("canon") == pytest.approx(settings.timings.canon_capture)
    assert sim.world.interference_frames == 0
    names = set(store.listdir(""))
    for angle in (0, 90, 180, 270):
        for cam in ("3", "5"):
            assert {f"N{cam}_{angle}.jpg", f"NP{cam}_{angle}.jpg",
                    f"NP{cam}_{angle}.h5"} <= names
    assert len(store.checkpoints) == settings.stops
    assert len(store.checkpoints[0]) == 6  # the first stop's views were committed alone
    reader = ObjectReader(store)
    assert reader.angles() == [0, 90, 180, 270]
    depth = reader.depth_units("NP3", 90)
    assert depth.dtype == np.uint16 and depth.shape == (240, 320)
    hit = depth[depth > 0] * 1e-4
    assert hit.min() > 0.5 and hit.max() < 1.0  # the box and board, ~0.75 m away


def test_the_report_follows_the_configured_timings(tmp_path):
    timings = DeviceTimings(canon_capture=3.0, rotate=1.0)
    settings = small_settings(timings=timings, stops=2)
    sim = build_simulated_rig(settings, box())
    report = scan(sim.rig, ObjectWriter(LocalFolder(tmp_path / "o")), 2, timings)
    assert report.mean_step("capture") == pytest.approx(3.0)  # the Canons are now slowest
    assert report.total == pytest.approx(report.bound, rel=0.05)
    assert "Total time for one object" in report.table()


def test_simultaneous_emitters_degrade_depth(tmp_path):
    sim = build_simulated_rig(small_settings(), box())
    np3, np5 = sim.rig.carmines
    for carmine in sim.rig.carmines:
        carmine.start_streams()
    np3.ir_emitter(True)
    np5.ir_emitter(True)
    np3.capture_depth()
    assert sim.world.interference_frames == 1
    np5.ir_emitter(False)
    np3.capture_depth()
    assert sim.world.interference_frames == 1
    np3.ir_emitter(False)
    assert not np3.capture_depth().any()  # no projected pattern, no depth


def test_an_existing_scan_is_never_overwritten(tmp_path):
    settings = small_settings(stops=1)
    folder = tmp_path / "obj"
    scan(build_simulated_rig(settings, box()).rig, ObjectWriter(LocalFolder(folder)), 1,
         settings.timings)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    with pytest.raises(PartialScanError, match="never overwritten"):
        scan(build_simulated_rig(settings, box()).rig, ObjectWriter(LocalFolder(folder)), 1,
             settings.timings)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_a_device_failure_keeps_the_stops_already_captured(tmp_path):
    settings = small_settings(stops=4)
    sim = build_simulated_rig(settings, box())
    canon = sim.rig.canons[0]
    calls = {"n": 0}
    original = canon.capture

    def failing() -> np.ndarray:
        calls["n"] += 1
        if calls["n"] == 3:
            raise DeviceError(f"{canon.name}: USB transfer failed")
        return original()

    canon.capture = failing  # type: ignore[method-assign]
    store = CountingFolder(tmp_path / "obj")
    with pytest.raises(DeviceError, match="USB transfer failed"):
        scan(sim.rig, ObjectWriter(store), 4, settings.timings)
    assert len(store.checkpoints) == 2
    assert ObjectReader(store).angles() == [0, 90]


def test_bad_stop_counts_are_refused(tmp_path):
    sim = build_simulated_rig(small_settings(), box())
    with pytest.raises(ScanInputError, match="divisor of 360"):
        scan(sim.rig, ObjectWriter(LocalFolder(tmp_path)), 7, DeviceTimings())
    with pytest.raises(ScanInputError, match="divisor of 360"):
        small_settings(stops=0)
