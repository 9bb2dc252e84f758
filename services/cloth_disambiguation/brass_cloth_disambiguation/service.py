"""The Brass wrapper of ``hmm``: brass/cloth_disambiguation.

The candidate articles, their meshes and precomputed simulations come from the mapped
``articles`` dataset (``brass_cloth.library`` describes its layout); the service keeps no
state beyond the caches ``@startup`` builds from it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from brass_cloth.article import ArticleSpec, build_article
from brass_cloth.contour import check_contour
from brass_cloth.library import ArticleLibrary
from brass_cloth.outlines import parse_clothing_type

from brass import (
    Float,
    Json,
    Matrix,
    Mesh,
    Service,
    String,
    ValidationError,
    Vector,
    data_resource,
    input,
    output,
    startup,
)

from .hmm import check_heights, disambiguate


@data_resource("articles", type="binary",
               doc="article dataset: articles/<name>/{article.json,mesh.npz,heights.npy,"
                   "pairs.npz} and params.json (brass_cloth.library)")
class ClothDisambiguation(Service):
    """Identify a held clothing article and how it is held (Cusumano-Towner et al., ICRA
    2011): an HMM over (article, grasp state) fed the heights measured during repeated
    lowest-point regrasps and the silhouette contour seen when held by two points."""

    version = "1.0.0"

    @startup
    def load_articles(self) -> None:
        self.library = ArticleLibrary.read(
            Path(self.data_resources["articles"].get_file_path_for("/")))

    @input(Vector, "heights", "height (m) of the article held by one gripper, measured after "
           "the pick-up (left gripper) and after each lowest-point regrasp")
    @input(Matrix[...], "contours", "observed silhouette contour(s) of the final two-point "
           "grasp, K×2 (u, v) in metres in the gripper plane: u along the grippers (left "
           "gripper at +s/2), v up, origin midway between the grippers")
    @input(String[...], "candidate_articles", "names of articles in the 'articles' dataset")
    @output(String[...], "articles", "article of each grasp state, most likely first")
    @output(Matrix, "grasp_states", "M×2 (left vertex, right vertex), same order")
    @output(Vector, "probabilities", "posterior probability of each, same order")
    @output(Json, "belief", "per article: posterior probability, and the belief over the "
            "vertex held before the last regrasp (top 20 vertices)")
    def disambiguate(self, heights: np.ndarray, contours: list[np.ndarray],
                     candidate_articles: list[str]) -> tuple[list[str], np.ndarray,
                                                             np.ndarray, dict[str, object]]:
        """The posterior over (article, two-point grasp state) after the observations."""
        records = self.library.pick(candidate_articles)
        measured = check_heights(heights)
        if not contours:
            raise ValidationError("input 'contours': give at least one observed contour")
        observed = [check_contour(c, f"contours[{i}]") for i, c in enumerate(contours)]
        result = disambiguate(records, measured, observed, self.library.params,
                              self.library.solver_of)
        ranking = result.ranking
        belief: dict[str, object] = {}
        for name, held in result.held_belief.items():
            top = np.argsort(-held)[:20]
            belief[name] = {"probability": result.article_probabilities[name],
                            "held_vertex": {str(int(v)): float(held[v]) for v in top}}
        return ([h.article for h in ranking],
                np.array([[h.left, h.right] for h in ranking], dtype=float).reshape(-1, 2),
                np.array([h.probability for h in ranking]), belief)

    @output(String[...], "articles", "names of the articles in the mapped dataset")
    def list_articles(self) -> list[str]:
        """The candidate articles the mapped dataset holds."""
        return self.library.names

    @input(String, "article", "name of an article in the 'articles' dataset")
    @output(Mesh, "mesh", "the article's two-sided rest mesh")
    @output(Json, "landmarks", "named vertices (shoulders, hips, corners) and configurations")
    def article_mesh(self, article: str) -> tuple[Mesh, dict[str, object]]:
        """An article's mesh, so a client can draw beliefs or choose vertices."""
        record = self.library.get(article)
        return (Mesh(vertices=record.mesh.vertices, faces=record.mesh.faces),
                {"landmarks": record.landmarks,
                 "configurations": {k: list(v) for k, v in record.configurations.items()}})

    @input(String, "clothing_type", "t_shirt, long_sleeve_shirt, pants, skirt, towel, "
           "infant_bodysuit or infant_dress")
    @input(Vector, "dimensions", "the three measured dimensions (m), e.g. chest width, "
           "length, sleeve length for a shirt")
    @input(Float, "max_area", "largest triangle (m²); 0 for the default")
    @output(Mesh, "mesh", "the two-sided mesh (~300 triangles)")
    @output(Json, "landmarks", "named vertices and configurations")
    def generate_article(self, clothing_type: str, dimensions: np.ndarray,
                         max_area: float) -> tuple[Mesh, dict[str, object]]:
        """Mesh a garment from its type and three dimensions (section 3.3.1)."""
        kind = parse_clothing_type(clothing_type)
        dims = np.asarray(dimensions, dtype=float).reshape(-1)
        if len(dims) != 3:
            raise ValidationError(f"input 'dimensions': expected 3 dimensions, got {len(dims)}")
        if not np.isfinite(max_area) or max_area < 0:
            raise ValidationError(f"input 'max_area': must be ≥ 0, got {max_area}")
        article = build_article(ArticleSpec("generated", kind, (dims[0], dims[1], dims[2]),
                                            max_area or None))
        return (Mesh(vertices=article.mesh.vertices, faces=article.mesh.faces),
                {"landmarks": article.landmarks,
                 "configurations": {k: list(v) for k, v in article.configurations.items()}})
