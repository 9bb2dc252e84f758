"""The planning algorithm of section 3.2.4 of the source (Algorithms 3 and 4).

A vertex v_p is *graspable* in configuration X when no vertex farther than d₁ from it
geodesically (on the rest mesh) is closer than d₂ to it in X (Algorithm 4). The directed
graspability graph has an edge from grasp state (v_p, v_q) to (v_s, v_t) when both v_s and v_t
are graspable in the simulated configuration of (v_p, v_q) (Algorithm 3); Dijkstra finds the
fewest regrasps from the estimated state to the desired one.

Simulating all N² pairs took the source two hours per article; here the graph's inner nodes
are the pairs cached in the article dataset (those reachable from lowest-point grasps, and
their mirror images) and the pairs of the article's landmarks (corners, shoulders, hips,
cuffs), simulated on demand when Dijkstra reaches them. The landmark pairs are needed: the
convex model lets cloth compress freely, so pants hung by their hems bunch the waist into
one spot where no hip is graspable, and the plan has to pass through, say, a hem and a
crotch corner. The desired state is a sink: it needs no simulation.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from brass_cloth.errors import ClothInputError

Pair = tuple[int, int]


@dataclass(frozen=True)
class GraspabilityThresholds:
    geodesic: float = 0.10    # d₁, m
    euclidean: float = 0.03   # d₂, m


@dataclass(frozen=True)
class Plan:
    states: list[Pair]


def graspable(geodesics: np.ndarray, positions: np.ndarray,
              thresholds: GraspabilityThresholds) -> np.ndarray:
    """Algorithm 4 for every vertex at once: a boolean mask of graspable vertices."""
    distance = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
    blocking = (geodesics > thresholds.geodesic) & (distance < thresholds.euclidean)
    return np.asarray(~blocking.any(axis=1))


def plan_regrasps(start: Pair, desired: Pair, nodes: list[Pair],
                  configuration: Callable[[Pair], np.ndarray | None],
                  geodesics: np.ndarray, thresholds: GraspabilityThresholds) -> Plan:
    """Fewest-regrasp sequence of two-point grasp states from ``start`` to ``desired``
    (either gripper order counts as the desired state). ``configuration(pair)`` simulates a
    state or returns None when it cannot be held. Raises ClothInputError when no plan
    exists."""
    targets = {desired, (desired[1], desired[0])}
    if start in targets:
        return Plan([start])
    candidates = [n for n in dict.fromkeys(nodes) if n != start] + list(targets)
    best: dict[Pair, int] = {start: 0}
    previous: dict[Pair, Pair] = {}
    queue: list[tuple[int, Pair]] = [(0, start)]
    while queue:
        cost, node = heapq.heappop(queue)
        if node in targets:
            return Plan(_path(previous, node))
        if cost > best.get(node, 1 << 30):
            continue
        positions = configuration(node)
        if positions is None:
            continue
        ok = graspable(geodesics, positions, thresholds)
        for nxt in candidates:
            if ok[nxt[0]] and ok[nxt[1]] and cost + 1 < best.get(nxt, 1 << 30):
                best[nxt] = cost + 1
                previous[nxt] = node
                heapq.heappush(queue, (cost + 1, nxt))
    raise ClothInputError(f"input 'desired': no sequence of regrasps reaches {list(desired)} "
                          f"from {list(start)}: in no reachable configuration are both points "
                          "graspable")


def _path(previous: dict[Pair, Pair], end: Pair) -> list[Pair]:
    path = [end]
    while path[-1] in previous:
        path.append(previous[path[-1]])
    return path[::-1]
