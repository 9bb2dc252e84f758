"""A virtual clock for simulated devices: a device call "takes" its latency in virtual time,
so a simulated 289 s scan finishes as fast as the renderer allows.

Threads that take part in the timeline are *participants*. Virtual time only moves when
every participant is asleep (in :meth:`VirtualClock.sleep`); it then jumps to the earliest
wake-up. A thread waiting for others (:meth:`VirtualClock.join`) stops being a participant
while it waits, so parallel device calls overlap exactly as they would in real time.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    """What the orchestration needs from time: now, sleep, and parallel work."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...

    def spawn(self, target: Callable[[], None], name: str) -> threading.Thread: ...

    def join(self, threads: list[threading.Thread]) -> None: ...


class WallClock:
    """Real time, for real drivers."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)

    def spawn(self, target: Callable[[], None], name: str) -> threading.Thread:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        return thread

    def join(self, threads: list[threading.Thread]) -> None:
        for thread in threads:
            thread.join()


class VirtualClock:
    """Discrete-event time shared by threads; the creating thread is a participant."""

    def __init__(self) -> None:
        self._now = 0.0
        self._cond = threading.Condition()
        self._participants = 1
        self._sleepers: list[tuple[float, int]] = []
        self._seq = itertools.count()

    def now(self) -> float:
        with self._cond:
            return self._now

    def _advance_if_idle(self) -> None:
        # Called with the condition held.
        if self._sleepers and len(self._sleepers) >= self._participants:
            self._now = max(self._now, self._sleepers[0][0])
            while self._sleepers and self._sleepers[0][0] <= self._now:
                heapq.heappop(self._sleepers)
            self._cond.notify_all()

    def sleep(self, seconds: float) -> None:
        if seconds < 0:
            raise ValueError(f"sleep: expected a duration >= 0 s, got {seconds}")
        with self._cond:
            entry = (self._now + seconds, next(self._seq))
            heapq.heappush(self._sleepers, entry)
            self._advance_if_idle()
            while self._now < entry[0] or entry in self._sleepers:
                self._cond.wait()

    def _leave(self) -> None:
        with self._cond:
            self._participants -= 1
            self._advance_if_idle()

    def _enter(self) -> None:
        with self._cond:
            self._participants += 1

    def spawn(self, target: Callable[[], None], name: str) -> threading.Thread:
        """Start ``target`` in a participant thread (counted before it starts, so time
        cannot run ahead of it)."""
        self._enter()

        def run() -> None:
            try:
                target()
            finally:
                self._leave()

        thread = threading.Thread(target=run, name=name, daemon=True)
        thread.start()
        return thread

    def join(self, threads: list[threading.Thread]) -> None:
        """Wait for ``threads`` without holding virtual time back."""
        self._leave()
        try:
            for thread in threads:
                thread.join()
        finally:
            self._enter()
