"""Device latencies (Table 4.1 of the source by default), the critical-path bound of the
capture schedule of Section 4.1.2, and the timing report a scan produces.

Per stop the schedule runs three branches in parallel: every Canon captures (all at once),
every Carmine captures colour (all at once), and one thread cycles the Carmines' IR emitters
(on, depth frame, off) in sequence; then the turntable rotates. The bound is therefore
``startup + stops * (max(canon, color, carmines * (on + depth + off)) + rotate) + shutdown``,
where startup is the PhotoBench's, then every Carmine's (in parallel: streams, emitter off).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

from .errors import ScanInputError


@dataclass(frozen=True)
class DeviceTimings:
    """Seconds per device action. Defaults reproduce Table 4.1: five depth frames in
    sequence take 1.82 s (0.25 s of emitter switching plus 0.114 s of frame each)."""

    photobench_startup: float = 3.5
    carmine_startup: float = 9.3
    canon_capture: float = 1.2
    carmine_color: float = 0.07
    ir_emitter_on: float = 0.125
    ir_emitter_off: float = 0.125
    carmine_depth: float = 0.114
    rotate: float = 0.48
    shutdown: float = 0.49
    # Stopping and restarting a depth stream instead of switching the emitter (Sec. 4.1.2).
    stream_restart: float = 0.5

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not value >= 0:
                raise ScanInputError(f"timing {name!r}: expected seconds >= 0, got {value}")

    @property
    def depth_cycle(self) -> float:
        """One Carmine's turn in the IR cycle."""
        return self.ir_emitter_on + self.carmine_depth + self.ir_emitter_off


def stop_bound(timings: DeviceTimings, canons: int, carmines: int) -> float:
    """The capture step of one stop: its slowest parallel branch."""
    branches = [timings.canon_capture if canons else 0.0,
                timings.carmine_color if carmines else 0.0,
                carmines * timings.depth_cycle]
    return max(branches)


def startup_bound(timings: DeviceTimings, carmines: int) -> float:
    carmine = timings.carmine_startup + timings.ir_emitter_off if carmines else 0.0
    return timings.photobench_startup + carmine


def critical_path(timings: DeviceTimings, stops: int, canons: int, carmines: int) -> float:
    """Shortest possible duration of a scan under the schedule of Section 4.1.2."""
    startup = startup_bound(timings, carmines)
    per_stop = stop_bound(timings, canons, carmines) + timings.rotate
    return startup + stops * per_stop + timings.shutdown


def serial_sum(timings: DeviceTimings, stops: int, canons: int, carmines: int) -> float:
    """The same scan with every device action one after another."""
    startup = timings.photobench_startup + carmines * (timings.carmine_startup
                                                       + timings.ir_emitter_off)
    per_stop = (canons * timings.canon_capture + carmines * timings.carmine_color
                + carmines * timings.depth_cycle + timings.rotate)
    return startup + stops * per_stop + carmines * timings.shutdown


@dataclass(frozen=True)
class Span:
    """One device action on the virtual (or real) timeline."""

    step: str
    device: str
    stop: int  # turntable stop index; -1 for startup and shutdown
    start: float
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass
class TimingReport:
    """What a scan measured, step by step, next to the bound it should meet."""

    stops: int
    canons: int
    carmines: int
    timings: DeviceTimings
    spans: list[Span] = field(default_factory=list)
    phases: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def total(self) -> float:
        return max((end for _, end in self.phases.values()), default=0.0) - min(
            (start for start, _ in self.phases.values()), default=0.0)

    @property
    def bound(self) -> float:
        return critical_path(self.timings, self.stops, self.canons, self.carmines)

    @property
    def serial(self) -> float:
        return serial_sum(self.timings, self.stops, self.canons, self.carmines)

    def mean_step(self, step: str) -> float:
        """Mean per-stop duration of a step: the union of its spans within each stop."""
        per_stop: dict[int, list[Span]] = defaultdict(list)
        for span in self.spans:
            if span.step == step:
                per_stop[span.stop].append(span)
        if not per_stop:
            return 0.0
        lengths = [max(s.end for s in spans) - min(s.start for s in spans)
                   for spans in per_stop.values()]
        return sum(lengths) / len(lengths)

    def phase(self, name: str) -> float:
        start, end = self.phases.get(name, (0.0, 0.0))
        return end - start

    def rows(self) -> list[tuple[str, float, float]]:
        """(step, measured s, Table 4.1 s) in the order of Table 4.1."""
        return [
            ("Ortery PhotoBench startup", self.mean_step("photobench_startup"), 3.5),
            ("Carmine startup (depth and color)", self.mean_step("carmine_startup"), 9.3),
            ("Capture images (in parallel), per stop", self.mean_step("capture"), 1.82),
            ("  Canon T3 images (all in parallel)", self.mean_step("canon"), 1.2),
            ("  Carmine color (all in parallel)", self.mean_step("color"), 0.07),
            ("  Carmine depth (all in sequence)", self.mean_step("depth"), 1.82),
            ("Rotate turntable", self.mean_step("rotate"), 0.48),
            ("Total capture time", self.phase("capture"), 276.0),
            ("Shutdown", self.mean_step("shutdown"), 0.49),
            ("Total time for one object", self.total, 289.0),
        ]

    def table(self) -> str:
        lines = [f"{'step':42s} {'measured s':>11s} {'Table 4.1 s':>12s}"]
        lines += [f"{name:42s} {measured:11.3f} {source:12.2f}"
                  for name, measured, source in self.rows()]
        lines.append(f"{'critical-path bound':42s} {self.bound:11.3f}")
        lines.append(f"{'serial sum of device actions':42s} {self.serial:11.3f}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, object]:
        return {"stops": self.stops, "canons": self.canons, "carmines": self.carmines,
                "total_s": self.total, "critical_path_s": self.bound,
                "serial_sum_s": self.serial,
                "steps": [{"step": n, "measured_s": m, "source_s": s}
                          for n, m, s in self.rows()]}
