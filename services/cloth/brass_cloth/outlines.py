"""Planar garment outlines from a clothing type and three measured dimensions.

Section 3.3.1 of the source: "The user measures three dimensions on the garment, identifies
the clothing type (e.g. shirt, pants, skirt, etc.), and an appropriate cloth model is
generated." The source does not give its templates; these are ours. Each outline is a simple
counter-clockwise polygon in metres (u across, v up, the garment's top at the largest v) with
named landmarks (shoulders, hips, corners) from which the desired configurations of section
3.2.4 ("hold a t-shirt by the shoulders or a pair of pants by the hips") are defined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from .errors import ClothInputError


class ClothingType(str, Enum):
    T_SHIRT = "t_shirt"
    LONG_SLEEVE_SHIRT = "long_sleeve_shirt"
    PANTS = "pants"
    SKIRT = "skirt"
    TOWEL = "towel"
    INFANT_BODYSUIT = "infant_bodysuit"
    INFANT_DRESS = "infant_dress"


#: What the three dimensions mean for each type (metres), in order.
DIMENSION_NAMES: dict[ClothingType, tuple[str, str, str]] = {
    ClothingType.T_SHIRT: ("chest_width", "length", "sleeve_length"),
    ClothingType.LONG_SLEEVE_SHIRT: ("chest_width", "length", "sleeve_length"),
    ClothingType.PANTS: ("waist_width", "length", "inseam"),
    ClothingType.SKIRT: ("waist_width", "length", "hem_width"),
    ClothingType.TOWEL: ("width", "height", "corner_radius"),
    ClothingType.INFANT_BODYSUIT: ("chest_width", "length", "sleeve_length"),
    ClothingType.INFANT_DRESS: ("chest_width", "length", "hem_width"),
}


@dataclass(frozen=True)
class Outline:
    """A simple CCW polygon with named corner landmarks (indices into ``points``)."""

    points: np.ndarray
    landmarks: dict[str, int]
    configurations: dict[str, tuple[str, str]] = field(default_factory=dict)
    default_configuration: str = ""


def parse_clothing_type(value: str, where: str = "clothing_type") -> ClothingType:
    try:
        return ClothingType(value)
    except ValueError:
        raise ClothInputError(f"input {where!r}: unknown clothing type {value!r}; expected one "
                              f"of {[t.value for t in ClothingType]}") from None


def garment_outline(clothing_type: ClothingType, dimensions: tuple[float, float, float],
                    where: str = "dimensions") -> Outline:
    """The outline of a garment; dimensions ≤ 0 or proportions no garment has are refused."""
    dims = tuple(float(d) for d in dimensions)
    names = DIMENSION_NAMES[clothing_type]
    if len(dims) != 3 or not all(math.isfinite(d) for d in dims):
        raise ClothInputError(f"input {where!r}: expected three finite dimensions {names} in "
                              f"metres, got {list(dimensions)}")
    for name, value in zip(names, dims):
        if value <= 0:
            raise ClothInputError(f"input {where!r}: {name} must be > 0 m, got {value:g}")
    builder = _BUILDERS[clothing_type]
    outline = builder(*dims, where=where)
    if not is_simple_polygon(outline.points):
        raise ClothInputError(f"input {where!r}: a {clothing_type.value} of "
                              f"{dict(zip(names, dims))} gives a self-intersecting outline; "
                              "check the dimensions")
    return outline


def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise ClothInputError(f"input {where!r}: {message}")


def _shirt(width: float, length: float, sleeve: float, where: str, angle_deg: float,
           hem_width: float | None = None, crotch: bool = False) -> Outline:
    """Front view of a shirt laid flat, sleeves pointing down-out at ``angle_deg``."""
    _require(sleeve < 2.5 * length, where, "sleeve_length must be below 2.5 × length")
    armhole = 0.38 * min(width, length)
    neck_half, neck_drop = 0.18 * width, min(0.07, 0.12 * length)
    angle = math.radians(angle_deg)
    out = np.array([math.cos(angle), -math.sin(angle)])
    up = np.array([math.sin(angle), math.cos(angle)])
    armpit = np.array([width / 2, length - armhole])
    cuff_low = armpit + sleeve * out
    cuff_high = cuff_low + 0.8 * armhole * up
    shoulder = np.array([width / 2 - 0.02 * width, length])
    hem = (hem_width or width) / 2
    right: list[tuple[str, np.ndarray]] = []
    if crotch:
        flap = 0.18 * width
        right += [("crotch_right", np.array([flap, 0.0])),
                  ("hip_right", np.array([width / 2, 0.22 * length]))]
    else:
        right += [("hem_right", np.array([hem, 0.0]))]
    right += [("armpit_right", armpit), ("cuff_low_right", cuff_low),
              ("cuff_high_right", cuff_high), ("shoulder_right", shoulder),
              ("neck_right", np.array([neck_half, length]))]
    return _mirror(right, top_center=("neck_front", np.array([0.0, length - neck_drop])),
                   configurations={"shoulders": ("shoulder_left", "shoulder_right")},
                   default="shoulders")


def _mirror(right: list[tuple[str, np.ndarray]], top_center: tuple[str, np.ndarray] | None,
            configurations: dict[str, tuple[str, str]], default: str,
            bottom_center: tuple[str, np.ndarray] | None = None) -> Outline:
    """Right half (bottom to top) mirrored into a CCW outline."""
    names: list[str] = []
    points: list[np.ndarray] = []
    if bottom_center is not None:
        names.append(bottom_center[0])
        points.append(bottom_center[1])
    for name, point in right:
        names.append(name)
        points.append(point)
    if top_center is not None:
        names.append(top_center[0])
        points.append(top_center[1])
    for name, point in reversed(right):
        names.append(name.replace("_right", "_left"))
        points.append(point * np.array([-1.0, 1.0]))
    array = np.array(points, dtype=float)
    return Outline(array, {n: i for i, n in enumerate(names)}, configurations, default)


def t_shirt(width: float, length: float, sleeve: float, where: str = "dimensions") -> Outline:
    return _shirt(width, length, sleeve, where, angle_deg=35)


def long_sleeve_shirt(width: float, length: float, sleeve: float,
                      where: str = "dimensions") -> Outline:
    return _shirt(width, length, sleeve, where, angle_deg=60)


def infant_bodysuit(width: float, length: float, sleeve: float,
                    where: str = "dimensions") -> Outline:
    return _shirt(width, length, sleeve, where, angle_deg=30, crotch=True)


def infant_dress(width: float, length: float, hem: float, where: str = "dimensions") -> Outline:
    _require(hem < 3 * width, where, "hem_width must be below 3 × chest_width")
    return _shirt(width, length, 0.12 * width, where, angle_deg=25, hem_width=hem)


def pants(waist: float, length: float, inseam: float, where: str = "dimensions") -> Outline:
    _require(inseam < 0.95 * length, where, "inseam must be below 0.95 × length")
    hip = 0.54 * waist
    leg = 0.44 * waist
    right = [("hem_inner_right", np.array([hip - leg, 0.0])),
             ("hem_outer_right", np.array([hip, 0.0])),
             ("hip_right", np.array([waist / 2, length]))]
    return _mirror(right, top_center=None,
                   configurations={"hips": ("hip_left", "hip_right")}, default="hips",
                   bottom_center=("crotch", np.array([0.0, inseam])))


def skirt(waist: float, length: float, hem: float, where: str = "dimensions") -> Outline:
    right = [("hem_right", np.array([hem / 2, 0.0])),
             ("waist_right", np.array([waist / 2, length]))]
    return _mirror(right, top_center=None,
                   configurations={"waist": ("waist_left", "waist_right")}, default="waist")


def towel(width: float, height: float, radius: float, where: str = "dimensions") -> Outline:
    _require(radius < 0.5 * min(width, height), where,
             "corner_radius must be below half the shorter side")
    names: list[str] = []
    points: list[np.ndarray] = []
    corners = [("corner_bottom_right", (width / 2, 0.0), -90),
               ("corner_top_right", (width / 2, height), 0),
               ("corner_top_left", (-width / 2, height), 90),
               ("corner_bottom_left", (-width / 2, 0.0), 180)]
    for name, (cu, cv), start in corners:
        center = np.array([cu - math.copysign(radius, cu), cv + (radius if cv == 0 else -radius)])
        for k, step in enumerate((0, 45, 90)):
            a = math.radians(start + step)
            names.append(name if k == 1 else f"{name}_{k}")
            points.append(center + radius * np.array([math.cos(a), math.sin(a)]))
    return Outline(np.array(points), {n: i for i, n in enumerate(names)},
                   {"top_corners": ("corner_top_left", "corner_top_right")}, "top_corners")


_BUILDERS = {
    ClothingType.T_SHIRT: t_shirt,
    ClothingType.LONG_SLEEVE_SHIRT: long_sleeve_shirt,
    ClothingType.PANTS: pants,
    ClothingType.SKIRT: skirt,
    ClothingType.TOWEL: towel,
    ClothingType.INFANT_BODYSUIT: infant_bodysuit,
    ClothingType.INFANT_DRESS: infant_dress,
}


def polygon_area(points: np.ndarray) -> float:
    """Signed area (positive for counter-clockwise)."""
    u, v = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(u, np.roll(v, -1)) - np.dot(np.roll(u, -1), v))


def is_simple_polygon(points: np.ndarray) -> bool:
    """Counter-clockwise, no repeated vertex, no two non-adjacent edges intersecting."""
    n = len(points)
    if n < 3 or polygon_area(points) <= 0:
        return False
    a, b = points, np.roll(points, -1, axis=0)
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                if np.allclose(a[i], a[j]):
                    return False
                continue
            if _segments_cross(a[i], b[i], a[j], b[j]):
                return False
    return True


def _segments_cross(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> bool:
    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2 = orient(r, s, p), orient(r, s, q)
    d3, d4 = orient(p, q, r), orient(p, q, s)
    return (d1 * d2 <= 0) and (d3 * d4 <= 0) and not (d1 == d2 == 0)
