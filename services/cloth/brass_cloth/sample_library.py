"""A small article dataset built in seconds, for tests, demos and the end-to-end test: a
towel and a skirt with coarse meshes (~100 triangles), written in the layout of
``library``."""

from __future__ import annotations

from pathlib import Path

from .article import ArticleSpec, build_article
from .library import ArticleRecord, fast_solver, precompute, write_library
from .outlines import ClothingType
from .params import HmmParameters

SAMPLE_SPECS = (
    ArticleSpec("small_towel", ClothingType.TOWEL, (0.30, 0.56, 0.03), max_area=40e-4),
    ArticleSpec("small_skirt", ClothingType.SKIRT, (0.26, 0.36, 0.44), max_area=40e-4),
)


def sample_records(params: HmmParameters | None = None,
                   specs: tuple[ArticleSpec, ...] = SAMPLE_SPECS) -> list[ArticleRecord]:
    params = params or HmmParameters()
    records = []
    for spec in specs:
        article = build_article(spec)
        records.append(precompute(article, fast_solver(article), params))
    return records


def write_sample_library(root: Path, params: HmmParameters | None = None) -> list[ArticleRecord]:
    params = params or HmmParameters()
    records = sample_records(params)
    write_library(Path(root), records, params)
    return records
