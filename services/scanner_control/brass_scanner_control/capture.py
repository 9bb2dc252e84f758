"""Capture orchestration (Section 4.1.2): start the devices, then at every turntable stop run
one thread per Canon, one per Carmine colour stream and one thread that cycles the Carmines'
IR emitters (on, depth frame, off) so their patterns never interfere; when all are done,
write the stop's views, checkpoint the dataset and rotate.

Every device action is timed on the rig's clock into a :class:`TimingReport` (Table 4.1).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import TypeVar

import numpy as np

from .devices import RGBDCamera, Rig
from .errors import DeviceError, ScanInputError
from .layout import ObjectWriter
from .timing import DeviceTimings, Span, TimingReport

Progress = Callable[[float, str], None]
T = TypeVar("T")


def _no_progress(fraction: float, message: str) -> None:
    return None


@dataclass
class StopViews:
    """Everything captured at one turntable stop."""

    angle_deg: int
    canon: dict[str, np.ndarray] = field(default_factory=dict)
    color: dict[str, np.ndarray] = field(default_factory=dict)
    depth: dict[str, np.ndarray] = field(default_factory=dict)


class _Timeline:
    """Collects spans from device threads, and the first exception any thread raised."""

    def __init__(self, rig: Rig, report: TimingReport) -> None:
        self.rig, self.report = rig, report
        self._lock = threading.Lock()
        self.errors: list[BaseException] = []

    def timed(self, step: str, device: str, stop: int, action: Callable[[], T]) -> T:
        start = self.rig.clock.now()
        result = action()
        with self._lock:
            self.report.spans.append(Span(step, device, stop, start, self.rig.clock.now()))
        return result

    def thread(self, name: str, body: Callable[[], None]) -> threading.Thread:
        def guarded() -> None:
            try:
                body()
            except BaseException as exc:  # re-raised in the orchestrating thread
                with self._lock:
                    self.errors.append(exc)

        return self.rig.clock.spawn(guarded, name)

    def join(self, threads: list[threading.Thread]) -> None:
        self.rig.clock.join(threads)
        if self.errors:
            error = self.errors[0]
            self.errors.clear()
            if isinstance(error, DeviceError):
                raise error
            raise DeviceError(f"device thread failed: {error!r}") from error


def _startup(rig: Rig, line: _Timeline) -> None:
    line.timed("photobench_startup", "turntable", -1, rig.turntable.start)
    rig.lights.set(True)

    def start(carmine_index: int) -> Callable[[], None]:
        carmine = rig.carmines[carmine_index]

        def body() -> None:
            line.timed("carmine_startup", carmine.name, -1, carmine.start_streams)
            line.timed("carmine_startup", carmine.name, -1, lambda: carmine.ir_emitter(False))
        return body

    line.join([line.thread(f"start-{c.name}", start(i)) for i, c in enumerate(rig.carmines)])


def depth_with_emitter(camera: RGBDCamera) -> np.ndarray:
    """One depth frame with only this Carmine's emitter on (Section 4.1.2)."""
    camera.ir_emitter(True)
    try:
        return camera.capture_depth()
    finally:
        camera.ir_emitter(False)


def _capture_stop(rig: Rig, line: _Timeline, stop: int, angle: int) -> StopViews:
    views = StopViews(angle)

    def canon(i: int) -> Callable[[], None]:
        camera = rig.canons[i]
        return lambda: views.canon.__setitem__(
            camera.name, line.timed("canon", camera.name, stop, camera.capture))

    def color(i: int) -> Callable[[], None]:
        camera = rig.carmines[i]
        return lambda: views.color.__setitem__(
            camera.name, line.timed("color", camera.name, stop, camera.capture_color))

    def ir_cycle() -> None:
        for camera in rig.carmines:
            views.depth[camera.name] = line.timed("depth", camera.name, stop,
                                                  partial(depth_with_emitter, camera))

    start = rig.clock.now()
    threads = [line.thread(f"canon-{c.name}", canon(i)) for i, c in enumerate(rig.canons)]
    threads += [line.thread(f"color-{c.name}", color(i)) for i, c in enumerate(rig.carmines)]
    threads.append(line.thread("ir-cycle", ir_cycle))
    line.join(threads)
    line.report.spans.append(Span("capture", "rig", stop, start, rig.clock.now()))
    return views


def write_stop(writer: ObjectWriter, views: StopViews) -> None:
    for name, image in views.canon.items():
        writer.rgb(name, views.angle_deg, image)
    for name, image in views.color.items():
        writer.rgb(name, views.angle_deg, image)
    for name, units in views.depth.items():
        writer.depth(name, views.angle_deg, units)


def _shutdown(rig: Rig, line: _Timeline) -> None:
    def stop(carmine_index: int) -> Callable[[], None]:
        carmine = rig.carmines[carmine_index]

        def body() -> None:
            line.timed("shutdown", carmine.name, -1, carmine.stop_streams)
        return body
    line.join([line.thread(f"stop-{c.name}", stop(i)) for i, c in enumerate(rig.carmines)])


def scan(rig: Rig, writer: ObjectWriter, stops: int, timings: DeviceTimings,
         progress: Progress = _no_progress,
         on_stop: Callable[[StopViews], None] | None = None) -> TimingReport:
    """Capture ``stops`` evenly spaced turntable stops into ``writer``, checkpointing after
    each; returns the timing report. ``timings`` are the latencies the bound is checked
    against (the simulated devices' own, or a real rig's measured ones)."""
    if not isinstance(stops, int) or stops < 1 or 360 % stops:
        raise ScanInputError(f"stops: expected a divisor of 360 (whole-degree steps), got "
                             f"{stops!r}")
    if not rig.carmines:
        raise ScanInputError("rig: expected at least the reference Carmine")
    writer.begin()
    report = TimingReport(stops, len(rig.canons), len(rig.carmines), timings)
    line = _Timeline(rig, report)
    t0 = rig.clock.now()
    _startup(rig, line)
    report.phases["startup"] = (t0, rig.clock.now())
    capture_start = rig.clock.now()
    step = 360 // stops
    for stop in range(stops):
        angle = stop * step
        views = _capture_stop(rig, line, stop, angle)
        line.timed("rotate", "turntable", stop, partial(rig.turntable.rotate_to, angle + step))
        write_stop(writer, views)
        writer.checkpoint()
        if on_stop is not None:
            on_stop(views)
        progress((stop + 1) / stops, f"stop {stop + 1}/{stops} ({angle} deg)")
    report.phases["capture"] = (capture_start, rig.clock.now())
    shutdown_start = rig.clock.now()
    _shutdown(rig, line)
    report.phases["shutdown"] = (shutdown_start, rig.clock.now())
    return report
