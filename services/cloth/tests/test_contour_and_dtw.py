# ruff: noqa: F811
import numpy as np
import pytest
from brass_cloth.contour import (
    canonical,
    check_contour,
    configuration_contour,
    features,
    silhouette,
)
from brass_cloth.dtw import (
    DtwCostLikelihood,
    dtw_alignment,
    dtw_cost,
    fit_dtw_likelihood,
    follow_alignment,
)
from brass_cloth.errors import ClothInputError
from cloth_test_articles import towel  # noqa: F401 (pytest fixtures: parameters below share their names)


def _rectangle(width=0.4, height=0.6, n=200):
    t = np.linspace(0, 1, n, endpoint=False)
    perimeter = 2 * (width + height)
    s = t * perimeter
    u = np.interp(s, [0, width, width + height, 2 * width + height, perimeter],
                  [-width / 2, width / 2, width / 2, -width / 2, -width / 2])
    v = np.interp(s, [0, width, width + height, 2 * width + height, perimeter],
                  [-height, -height, 0, 0, -height])
    return np.column_stack([u, v])


def test_silhouette_of_two_overlapping_layers_is_their_union():
    pts = np.array([[0, 0], [0.3, 0], [0.3, 0.2], [0, 0.2]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]])   # both layers
    outline = silhouette(pts, faces, pixel=0.002)
    area = 0.5 * abs(np.dot(outline[:, 0], np.roll(outline[:, 1], -1))
                     - np.dot(np.roll(outline[:, 0], -1), outline[:, 1]))
    assert area == pytest.approx(0.06, rel=0.05)


def test_canonical_contours_are_ccw_and_start_at_the_left_gripper():
    rect = _rectangle()[::-1]                      # clockwise on purpose
    c = canonical(rect, np.array([0.2, 0.0]), n=100)
    assert len(c) == 100
    assert np.allclose(c[0], [0.2, 0.0], atol=0.02)
    signed = 0.5 * (np.dot(c[:, 0], np.roll(c[:, 1], -1)) - np.dot(np.roll(c[:, 0], -1), c[:, 1]))
    assert signed > 0


def test_dtw_is_zero_for_the_same_contour_and_grows_with_the_difference():
    left = np.array([0.2, 0.0])
    a = features(canonical(_rectangle(), left))
    b = features(canonical(_rectangle(0.44, 0.6), left))
    c = features(canonical(_rectangle(0.6, 0.4), left))
    assert dtw_cost(a, a) == pytest.approx(0.0, abs=1e-9)
    assert 0 < dtw_cost(a, b) < dtw_cost(a, c)


def test_alignment_of_a_resampled_copy_maps_corners_to_corners():
    left = np.array([0.2, 0.0])
    sim = canonical(_rectangle(), left, n=120)
    seen = canonical(_rectangle(n=333), left, n=120)
    path = dtw_alignment(features(sim), features(seen))
    corner = int(np.argmin(np.linalg.norm(sim - [-0.2, -0.6], axis=1)))
    assert np.linalg.norm(seen[follow_alignment(path, corner)] - [-0.2, -0.6]) < 0.02


def test_configuration_contour_sees_the_gripper_plane(towel):
    flat = towel.mesh.vertices[:, [2, 0, 1]].copy()      # rest shape turned into the (y, z) plane
    contour = configuration_contour(flat, towel.mesh.faces, np.array([0.12, 0.32]))
    assert contour[:, 0].min() == pytest.approx(-0.12, abs=0.01)
    assert contour[:, 1].max() == pytest.approx(0.32, abs=0.01)


def test_the_dtw_cost_density_is_normalised_and_continuous():
    model = DtwCostLikelihood(f=0.5, d=4.0)
    c = np.linspace(0, 20, 400001)
    integral = float(np.sum(np.exp(model.log_pdf(c))) * (c[1] - c[0]))
    assert integral == pytest.approx(1.0, rel=1e-3)
    assert model.log_pdf(0.5 - 1e-9) == pytest.approx(model.log_pdf(0.5 + 1e-9), abs=1e-6)


def test_fitting_recovers_the_cost_distribution():
    rng = np.random.default_rng(0)
    f, d = 0.8, 5.0
    flat = rng.random(20000) < f / (f + 1 / d)
    costs = np.where(flat, rng.uniform(0, f, 20000), f + rng.exponential(1 / d, 20000))
    fitted = fit_dtw_likelihood(costs)
    assert fitted.f == pytest.approx(f, rel=0.05) and fitted.d == pytest.approx(d, rel=0.1)


@pytest.mark.parametrize("contour, message", [
    (np.zeros((9, 2)), "at least 10 points, got 9"),
    (np.vstack([_rectangle(n=20)[:5], [[np.nan, 0]], _rectangle(n=20)[5:]]),
     "point 5 is not finite"),
    (np.zeros((20, 3)), "expected a K×2 contour"),
    (np.column_stack([np.arange(20.0), np.zeros(20)]), "lie on a line"),
])
def test_bad_contours_are_refused_naming_the_input(contour, message):
    with pytest.raises(ClothInputError, match=message) as info:
        check_contour(contour, "contours[0]")
    assert "'contours[0]'" in info.value.message
