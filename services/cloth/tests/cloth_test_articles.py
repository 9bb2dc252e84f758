"""Small articles shared by the cloth library's tests (coarse meshes keep solves short).

Not a conftest.py: the end-to-end tests import the repository's ``conftest`` by name, and a
second module of that name on the path would shadow it.
"""

from __future__ import annotations

import pytest
from brass_cloth.article import Article, ArticleSpec, build_article
from brass_cloth.outlines import ClothingType


@pytest.fixture(scope="session")
def towel() -> Article:
    return build_article(ArticleSpec("towel", ClothingType.TOWEL, (0.24, 0.32, 0.03),
                                     max_area=40e-4))


@pytest.fixture(scope="session")
def shirt() -> Article:
    return build_article(ArticleSpec("shirt", ClothingType.T_SHIRT, (0.40, 0.55, 0.18),
                                     max_area=60e-4))
