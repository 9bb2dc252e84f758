"""Seconds per stage of detection, the rows of the source's Table 2.9; filled as the stages
run (a ``time.perf_counter`` per stage, nothing when nobody reads it but the dict)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class StepTimes:
    """Seconds per detection step (Table 2.9), summed over the clusters of a scene."""

    steps: dict[str, float] = field(default_factory=dict)

    def add(self, step: str, start: float) -> float:
        """Charge the time since ``start`` to ``step``; returns now, the next step's start."""
        now = time.perf_counter()
        self.steps[step] = self.steps.get(step, 0.0) + now - start
        return now
