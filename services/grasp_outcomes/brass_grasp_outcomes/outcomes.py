"""Collective grasp learning: outcome reports from many robots, pooled into success-rate
estimates per object and grasp region, so that every robot learns from all of them
(DESIGN.md, "Data resources and datasets": collective learning runs on writable datasets).

A grasp is a gripper pose in the object's frame; its **region** is the face of the object
that the gripper approaches. The gripper closes along its own +z axis, so a grasp from
above has its z axis pointing down the object's -z, and lands in region ``top``; the six
regions are ``top``, ``bottom``, ``side+x``, ``side-x``, ``side+y`` and ``side-y``.

Each (object, region) has a Beta posterior over its success probability. Its prior is
centred on the object's pooled success rate and worth ``PRIOR_STRENGTH`` reports
(empirical-Bayes shrinkage): a region with few reports borrows strength from the object's
other regions, and every estimate sharpens as reports arrive from any robot. Intervals are
the posterior mean ± 1.96 posterior standard deviations, clipped to [0, 1].
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

REGIONS = ("top", "bottom", "side+x", "side-x", "side+y", "side-y")
PRIOR_STRENGTH = 4.0
_LABEL_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")


class OutcomeInputError(ValueError):
    """A report or query that cannot be used (bad label, bad pose)."""


def check_label(label: str) -> str:
    """Object labels are folder names such as ``plastic_banana`` (contract 11)."""
    if not isinstance(label, str) or not _LABEL_RE.match(label):
        raise OutcomeInputError(f"object label {label!r}: expected a folder name of letters, "
                                "digits, '_', '.' or '-' such as 'plastic_banana'")
    return label


def grasp_region(rotation: np.ndarray) -> str:
    """The region of a grasp whose gripper orientation is the 3×3 ``rotation`` (gripper
    frame -> object frame)."""
    approach = np.asarray(rotation, dtype=float)[:, 2]
    face = -approach  # the outward normal of the face the gripper comes from
    axis = int(np.argmax(np.abs(face)))
    positive = face[axis] >= 0
    if axis == 2:
        return "top" if positive else "bottom"
    return f"side{'+' if positive else '-'}{'xy'[axis]}"


@dataclass(frozen=True)
class Outcome:
    """One reported grasp attempt."""

    object: str
    region: str
    success: bool
    robot: str = ""
    position: tuple[float, ...] = (0.0, 0.0, 0.0)
    orientation: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
    time: float = 0.0

    def to_line(self) -> str:
        return json.dumps(asdict(self), separators=(",", ":")) + "\n"

    @classmethod
    def from_line(cls, line: str) -> Outcome:
        data = json.loads(line)
        return cls(data["object"], data["region"], bool(data["success"]), data.get("robot", ""),
                   tuple(data.get("position", (0, 0, 0))),
                   tuple(data.get("orientation", (0, 0, 0, 1))), data.get("time", 0.0))


def read_outcomes(text: str) -> list[Outcome]:
    return [Outcome.from_line(line) for line in text.splitlines() if line.strip()]


@dataclass(frozen=True)
class Estimate:
    """What everyone's reports say about one region of one object."""

    object: str
    region: str
    attempts: int
    successes: int
    rate: float    # posterior mean of the success probability
    lower: float
    upper: float

    def to_json(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if k not in ("object", "region")}


@dataclass(frozen=True)
class ObjectEstimate:
    object: str
    attempts: int
    successes: int
    rate: float
    regions: dict[str, Estimate] = field(default_factory=dict)

    def best(self) -> Estimate:
        """The region with the highest estimated success rate (more reports break ties)."""
        return max(self.regions.values(), key=lambda e: (e.rate, e.attempts))

    def to_json(self) -> dict[str, Any]:
        return {"attempts": self.attempts, "successes": self.successes, "rate": self.rate,
                "regions": {r: e.to_json() for r, e in self.regions.items()}}


def _posterior(label: str, region: str, attempts: int, successes: int, prior_rate: float,
               strength: float) -> Estimate:
    alpha = successes + strength * prior_rate
    beta = attempts - successes + strength * (1.0 - prior_rate)
    mean = alpha / (alpha + beta)
    spread = 1.96 * math.sqrt(mean * (1.0 - mean) / (alpha + beta + 1.0))
    return Estimate(label, region, attempts, successes, mean, max(0.0, mean - spread),
                    min(1.0, mean + spread))


def estimate_object(label: str, outcomes: Iterable[Outcome],
                    strength: float = PRIOR_STRENGTH) -> ObjectEstimate:
    counts = {region: [0, 0] for region in REGIONS}
    for outcome in outcomes:
        if outcome.object == label and outcome.region in counts:
            counts[outcome.region][0] += 1
            counts[outcome.region][1] += int(outcome.success)
    attempts = sum(n for n, _ in counts.values())
    successes = sum(s for _, s in counts.values())
    pooled = (successes + 1.0) / (attempts + 2.0)  # Laplace: 1/2 before any report
    regions = {region: _posterior(label, region, n, s, pooled, strength)
               for region, (n, s) in counts.items()}
    return ObjectEstimate(label, attempts, successes, pooled, regions)


def estimate_all(outcomes: Iterable[Outcome],
                 strength: float = PRIOR_STRENGTH) -> dict[str, ObjectEstimate]:
    by_object: dict[str, list[Outcome]] = {}
    for outcome in outcomes:
        by_object.setdefault(outcome.object, []).append(outcome)
    return {label: estimate_object(label, items, strength)
            for label, items in sorted(by_object.items())}
