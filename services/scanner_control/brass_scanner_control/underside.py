"""The object's underside, which no camera sees: the part of the surface between the lowest
observed points and the turntable the object rests on.

Section 4.3 leaves it to Poisson reconstruction, which "fills in small gaps"; the underside
is not small: a sixth of an apple's area lies below its lowest observed ring, 8 mm above
the table, where the surface faces down, away from every camera of the arc. Poisson's own
closure of that hole is partial and has the lowest density of the whole mesh, so density
trimming and the crop to the points' bounds cut it away and left the mesh open above the
table, millimetres short of the true surface everywhere underneath.

What is known there is the turntable: the object lies on or above the plane z = 0 of the
table frame, touching it. So the contact face is added to Poisson's input as points on the
plane, facing down, and Poisson joins it to the observed surface. Its outline is
extrapolated from the lowest observed band: each point there continues along the surface's
downward tangent (the direction in its tangent plane that descends fastest) until it meets
the plane: a vertical wall drops straight down, a surface curving under the object moves
inward, but no further than ``max_inward_slope`` times its height. The region those feet enclose
(filled on a grid, gaps closed) is the contact face. A concavity hidden inside it, such as
an apple's calyx, cannot be recovered and is closed flat.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class UndersideParams:
    band_m: float = 0.002            # how far above the lowest observed point the band reaches
    lowest_quantile: float = 0.001   # stray points below the surface do not set its bottom
    max_inward_slope: float = 2.0    # horizontal travel per metre of descent, at most
    gap_cells: int = 3               # gaps between feet closed, in grid cells
    min_band_points: int = 20


@dataclass(frozen=True)
class Underside:
    contact_points: np.ndarray   # (N, 3) on z = 0, table frame; normals are -z
    observed_from_m: float       # height of the lowest observed surface; below it, inferred


def lowest_band(points: np.ndarray, params: UndersideParams) -> tuple[np.ndarray, float]:
    """Indices of the points within ``band_m`` of the lowest observed height, and that
    height."""
    lowest = float(np.quantile(points[:, 2], params.lowest_quantile))
    return np.flatnonzero(points[:, 2] < lowest + params.band_m), lowest


def feet_on_table(points: np.ndarray, normals: np.ndarray,
                  max_inward_slope: float) -> np.ndarray:
    """(N, 2): where each point, followed down its surface's steepest-descent tangent, meets
    z = 0. Points on surfaces facing up or sideways drop straight down."""
    down = np.array([0.0, 0.0, -1.0])
    tangent = down - (normals @ down)[:, None] * normals
    length = np.linalg.norm(tangent, axis=1)
    curving_under = (normals[:, 2] < 0) & (length > 1e-6)
    feet = points[:, :2].copy()
    t = tangent[curving_under] / length[curving_under, None]
    height = np.maximum(points[curving_under, 2], 0.0)
    horizontal = t[:, :2] * (height / np.maximum(-t[:, 2], 1e-9))[:, None]
    run = np.linalg.norm(horizontal, axis=1)
    limit = max_inward_slope * height
    horizontal *= np.minimum(1.0, limit / np.maximum(run, 1e-12))[:, None]
    feet[curving_under] += horizontal
    return feet


def filled_region(xy: np.ndarray, cell_m: float, gap_cells: int) -> np.ndarray:
    """Centres (M, 2) of the grid cells of the region ``xy`` outlines: its cells with gaps
    up to ``2 * gap_cells`` closed and holes filled."""
    pad = gap_cells + 2
    origin = xy.min(axis=0) - pad * cell_m
    ij = np.floor((xy - origin) / cell_m).astype(int)
    grid = np.zeros(ij.max(axis=0) + pad + 1, bool)
    grid[ij[:, 0], ij[:, 1]] = True
    if gap_cells:
        # A square, not the default cross: a cross's tips reach past a one-cell gap in a
        # thin outline and the erosion reopens it.
        grid = ndimage.binary_closing(grid, np.ones((3, 3), bool), iterations=gap_cells)
    grid = ndimage.binary_fill_holes(grid)
    return (np.argwhere(grid) + 0.5) * cell_m + origin


def underside(points: np.ndarray, normals: np.ndarray, cell_m: float,
              params: UndersideParams) -> Underside:
    """The contact face of an object whose observed surface is ``points`` with outward
    ``normals`` (table frame, z up, the turntable at z = 0), sampled every ``cell_m``."""
    band, lowest = lowest_band(points, params)
    if len(band) < params.min_band_points:
        return Underside(np.zeros((0, 3)), lowest)
    feet = feet_on_table(points[band], normals[band], params.max_inward_slope)
    xy = filled_region(feet, cell_m, params.gap_cells)
    return Underside(np.column_stack([xy, np.zeros(len(xy))]), lowest)
