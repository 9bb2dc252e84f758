# ruff: noqa: F811
import numpy as np
import pytest
from brass_cloth.errors import ClothInputError
from brass_cloth.mesh import check_manifold, edges_of
from cloth_test_articles import towel  # noqa: F401 (pytest fixtures: parameters below share their names)


def test_two_sided_article_is_a_closed_oriented_manifold(towel):
    mesh = towel.mesh
    check_manifold(mesh.vertices, mesh.faces, "mesh", require_closed=True)
    edges = edges_of(mesh.faces)
    # Euler characteristic of a sphere: V − E + F = 2.
    assert mesh.n_vertices - len(edges) + mesh.n_faces == 2
    # The rim (where the layers meet) is shared; interior points exist once per layer.
    assert (~mesh.rim).sum() % 2 == 0 and 0 < mesh.rim.sum() < mesh.n_vertices


def _square():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=float)
    f = np.array([[0, 1, 2], [0, 2, 3]])
    return v, f


def test_an_open_square_is_accepted_but_not_as_closed():
    v, f = _square()
    check_manifold(v, f, "mesh")
    with pytest.raises(ClothInputError, match="closed mesh is required"):
        check_manifold(v, f, "mesh", require_closed=True)


def test_three_faces_on_one_edge_are_refused():
    v, f = _square()
    v = np.vstack([v, [[0.5, 0.5, 1.0]]])
    f = np.vstack([f, [[0, 2, 4]]])
    with pytest.raises(ClothInputError, match="input 'mesh'.*not a consistently oriented"):
        check_manifold(v, f, "mesh")


def test_a_bowtie_vertex_is_refused():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], dtype=float)
    f = np.array([[0, 1, 2], [0, 3, 4]])
    with pytest.raises(ClothInputError, match="vertex 0 joins several sheets"):
        check_manifold(v, f, "mesh")


def test_flipped_face_degenerate_face_and_pieces_are_refused():
    v, f = _square()
    with pytest.raises(ClothInputError, match="same direction"):
        check_manifold(v, np.array([[0, 1, 2], [0, 3, 2]]), "mesh")
    with pytest.raises(ClothInputError, match="zero area"):
        check_manifold(np.vstack([v, [[2, 0, 0]]]), np.array([[0, 1, 4]]), "mesh")
    two = np.vstack([v, v + 5])
    with pytest.raises(ClothInputError, match="several connected pieces"):
        check_manifold(two, np.vstack([f, f + 4]), "mesh")
    with pytest.raises(ClothInputError, match=r"indices must lie in \[0, 4\)"):
        check_manifold(v, np.array([[0, 1, 7]]), "mesh")
