"""The unseen underside: feet of the lowest observed band on the turntable, the contact face
they enclose, and a Poisson mesh that reaches the table instead of stopping where the
cameras stopped seeing."""

from __future__ import annotations

import numpy as np
import pytest
from brass_scanner_control.model import ModelParams, poisson_mesh
from brass_scanner_control.underside import (
    UndersideParams,
    feet_on_table,
    filled_region,
    underside,
)
from scipy.spatial import cKDTree


def test_a_wall_drops_straight_down_and_a_top_too():
    points = np.array([[0.03, 0.0, 0.01], [0.0, 0.02, 0.008]])
    normals = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    assert np.allclose(feet_on_table(points, normals, 2.0), points[:, :2])


def test_a_surface_curving_under_continues_inward_along_its_tangent():
    # 45 degrees down and out: the tangent descends inward at 45 degrees.
    normal = np.array([[1.0, 0.0, -1.0]]) / np.sqrt(2)
    foot = feet_on_table(np.array([[0.03, 0.0, 0.01]]), normal, 2.0)
    assert np.allclose(foot, [[0.02, 0.0]])


def test_a_surface_facing_almost_down_travels_no_further_than_the_slope_limit():
    normal = np.array([[0.05, 0.0, -1.0]]) / np.hypot(0.05, 1.0)
    foot = feet_on_table(np.array([[0.03, 0.0, 0.01]]), normal, 2.0)
    assert np.allclose(foot, [[0.01, 0.0]])


def test_a_ring_of_feet_encloses_a_filled_disc():
    angle = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    ring = 0.02 * np.column_stack([np.cos(angle), np.sin(angle)])
    cells = filled_region(ring, 0.001, 3)
    area = len(cells) * 0.001**2
    assert area == pytest.approx(np.pi * 0.02**2, rel=0.1)
    assert np.hypot(*cells.T).min() < 0.001   # the centre is filled, not only the ring


def cylinder_seen_from_above(radius: float = 0.03, height: float = 0.06,
                             lowest: float = 0.008) -> tuple[np.ndarray, np.ndarray]:
    """A cylinder's side above ``lowest`` and its top, every millimetre or so, with outward
    normals: what the cameras of the arc see of a can on the turntable."""
    angle = np.linspace(0, 2 * np.pi, int(2 * np.pi * radius / 0.001), endpoint=False)
    z = np.arange(lowest, height, 0.001)
    a, h = np.meshgrid(angle, z)
    side = np.column_stack([radius * np.cos(a.ravel()), radius * np.sin(a.ravel()), h.ravel()])
    side_n = np.column_stack([np.cos(a.ravel()), np.sin(a.ravel()), np.zeros(a.size)])
    x, y = np.meshgrid(np.arange(-radius, radius, 0.001), np.arange(-radius, radius, 0.001))
    inside = np.hypot(x, y) < radius - 0.0005
    top = np.column_stack([x[inside], y[inside], np.full(inside.sum(), height)])
    top_n = np.tile([0.0, 0.0, 1.0], (len(top), 1))
    return np.concatenate([side, top]), np.concatenate([side_n, top_n])


def test_the_contact_face_of_a_can_is_its_footprint():
    points, normals = cylinder_seen_from_above()
    face = underside(points, normals, 0.001, UndersideParams())
    assert face.observed_from_m == pytest.approx(0.008, abs=1e-4)
    assert np.all(face.contact_points[:, 2] == 0)
    assert len(face.contact_points) * 0.001**2 == pytest.approx(np.pi * 0.03**2, rel=0.1)
    assert np.hypot(*face.contact_points[:, :2].T).max() < 0.032


def test_the_poisson_mesh_reaches_the_turntable_under_the_can():
    points, normals = cylinder_seen_from_above()
    vertices, _ = poisson_mesh(points, normals, points, ModelParams(poisson_depth=7))
    assert vertices[:, 2].min() == 0.0   # rests on the table, never below it
    # The true bottom (a disc) and the lowest 8 mm of the side are near the mesh; Poisson
    # rounds the unseen edge between them by a few millimetres.
    r = np.linspace(0, 0.028, 15)
    bottom = np.column_stack([r, np.zeros_like(r), np.zeros_like(r)])
    low_side = np.column_stack([np.full(8, 0.03), np.zeros(8), np.arange(8) * 0.001])
    distance = cKDTree(vertices).query(np.concatenate([bottom, low_side]))[0]
    assert distance.max() < 0.004
    assert distance[:12].max() < 0.001


def test_without_the_contact_face_the_mesh_stops_where_the_points_stop():
    points, normals = cylinder_seen_from_above()
    vertices, _ = poisson_mesh(points, normals, points,
                               ModelParams(poisson_depth=7, underside=None))
    assert vertices[:, 2].min() > 0.006
