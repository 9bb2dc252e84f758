"""The virtual clock (parallel device calls overlap, time only moves when every thread
waits) and the Table 4.1 bound."""

from __future__ import annotations

import pytest
from brass_scanner_control.clock import VirtualClock
from brass_scanner_control.errors import ScanInputError
from brass_scanner_control.timing import DeviceTimings, critical_path, serial_sum, stop_bound


def test_parallel_sleeps_overlap_and_sequences_add_up():
    clock = VirtualClock()
    ends: dict[str, float] = {}

    def worker(name: str, durations: list[float]) -> None:
        for d in durations:
            clock.sleep(d)
        ends[name] = clock.now()

    threads = [clock.spawn(lambda n=n, d=d: worker(n, d), n)
               for n, d in {"a": [1.2], "b": [0.07], "c": [0.3, 0.3, 0.3]}.items()]
    clock.join(threads)
    assert ends == pytest.approx({"a": 1.2, "b": 0.07, "c": 0.9})
    assert clock.now() == pytest.approx(1.2)
    clock.sleep(0.5)
    assert clock.now() == pytest.approx(1.7)


def test_negative_sleep_is_refused():
    with pytest.raises(ValueError, match="duration >= 0"):
        VirtualClock().sleep(-1)


def test_table_4_1_defaults_give_the_sources_totals():
    t = DeviceTimings()
    assert stop_bound(t, 5, 5) == pytest.approx(1.82)
    assert 120 * (stop_bound(t, 5, 5) + t.rotate) == pytest.approx(276.0)
    assert critical_path(t, 120, 5, 5) == pytest.approx(289, abs=1.0)
    assert serial_sum(t, 120, 5, 5) > critical_path(t, 120, 5, 5)


def test_timings_must_be_non_negative():
    with pytest.raises(ScanInputError, match="'rotate'"):
        DeviceTimings(rotate=-0.1)
