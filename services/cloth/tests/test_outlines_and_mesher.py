import math

import numpy as np
import pytest
from brass_cloth.article import ArticleSpec, build_article
from brass_cloth.errors import ClothInputError
from brass_cloth.mesher import points_in_polygon, triangle_areas, triangulate_outline
from brass_cloth.outlines import (
    DIMENSION_NAMES,
    ClothingType,
    garment_outline,
    is_simple_polygon,
    polygon_area,
)

TYPICAL = {
    ClothingType.T_SHIRT: (0.46, 0.62, 0.2),
    ClothingType.LONG_SLEEVE_SHIRT: (0.5, 0.7, 0.6),
    ClothingType.PANTS: (0.4, 1.0, 0.75),
    ClothingType.SKIRT: (0.36, 0.5, 0.6),
    ClothingType.TOWEL: (0.5, 0.9, 0.03),
    ClothingType.INFANT_BODYSUIT: (0.22, 0.34, 0.06),
    ClothingType.INFANT_DRESS: (0.24, 0.4, 0.4),
}


@pytest.mark.parametrize("kind", list(ClothingType))
def test_every_type_gives_a_simple_outline_with_its_configurations(kind):
    outline = garment_outline(kind, TYPICAL[kind])
    assert is_simple_polygon(outline.points)
    assert outline.default_configuration in outline.configurations
    for a, b in outline.configurations.values():
        assert a in outline.landmarks and b in outline.landmarks


@pytest.mark.parametrize("kind", list(ClothingType))
def test_meshes_cover_the_outline_with_triangles_under_the_area_bound(kind):
    outline = garment_outline(kind, TYPICAL[kind])
    max_area = max(15e-4, polygon_area(outline.points) / 75)
    mesh = triangulate_outline(outline.points, max_area)
    areas = triangle_areas(mesh.points, mesh.triangles)
    assert areas.max() <= max_area + 1e-12
    assert math.isclose(areas.sum(), polygon_area(outline.points), rel_tol=1e-9)
    assert points_in_polygon(mesh.points[mesh.triangles].mean(axis=1), outline.points).all()


def test_two_sided_articles_have_about_300_triangles():
    counts = [build_article(ArticleSpec(k.value, k, TYPICAL[k])).mesh.n_faces
              for k in ClothingType]
    assert all(200 <= c <= 400 for c in counts), counts


def test_landmarks_are_rim_vertices_at_the_outline_corners():
    article = build_article(ArticleSpec("t", ClothingType.T_SHIRT, TYPICAL[ClothingType.T_SHIRT]))
    left, right = article.configurations["shoulders"]
    assert article.mesh.rim[left] and article.mesh.rim[right]
    # Shoulders are mirror images across u = 0 at the top of the shirt.
    a, b = article.mesh.vertices[left], article.mesh.vertices[right]
    assert a[0] == pytest.approx(-b[0]) and a[1] == pytest.approx(0.62) == b[1]


@pytest.mark.parametrize("dims, message", [
    ((0.4, 0.0, 0.7), "length must be > 0"),
    ((-0.4, 1.0, 0.7), "waist_width must be > 0"),
    ((0.4, float("nan"), 0.7), "three finite dimensions"),
    ((0.4, 1.0, 1.2), "inseam must be below"),
])
def test_bad_dimensions_are_refused_naming_the_input(dims, message):
    with pytest.raises(ClothInputError, match=message) as info:
        garment_outline(ClothingType.PANTS, dims)
    assert "'dimensions'" in info.value.message and info.value.status == 422


def test_dimension_names_cover_every_type():
    assert set(DIMENSION_NAMES) == set(ClothingType)


def test_points_in_polygon_on_a_concave_outline():
    poly = np.array([[0, 0], [2, 0], [2, 2], [1, 1], [0, 2]], dtype=float)
    inside = points_in_polygon(np.array([[0.5, 0.5], [1.0, 1.5], [1.5, 1.2], [3, 1]]), poly)
    assert inside.tolist() == [True, False, True, False]


def test_collinear_outline_samples_do_not_stall_the_mesher():
    # Found by meshing random dimensions: Qhull's flat sliver along two samples of one edge
    # looked like a chord between outline points and was "split" forever.
    outline = garment_outline(ClothingType.INFANT_DRESS, (0.2112, 0.3814, 0.2868))
    mesh = triangulate_outline(outline.points, max(15e-4, polygon_area(outline.points) / 75))
    assert math.isclose(triangle_areas(mesh.points, mesh.triangles).sum(),
                        polygon_area(outline.points), rel_tol=1e-9)


def test_random_dimensions_mesh_or_are_refused():
    rng = np.random.default_rng(3)
    for k in range(70):
        kind = list(ClothingType)[k % 7]
        dims = tuple(np.array(TYPICAL[kind]) * rng.uniform(0.6, 1.4, 3))
        try:
            outline = garment_outline(kind, dims)
        except ClothInputError:
            continue
        mesh = triangulate_outline(outline.points, max(15e-4, polygon_area(outline.points) / 75))
        assert len(mesh.triangles) > 10
