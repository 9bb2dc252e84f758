"""The bundled cloth disambiguation benchmark: its shipped files, its registration by
``brass up``, and ``brass bench run`` over it through the gateway."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from brass_cloth.library import article_names, read_params
from brass_cloth_disambiguation.benchmark import (
    ARTICLES_DATASET,
    BENCH_DATASET,
    TASK,
    cloth_spec,
    write_articles,
    write_benchmark,
)

from brass import Encoding, decode
from brass_datasets.benchmark import CASES_FOLDER, case_ids, parse_spec
from brass_datasets.bundled import bundled_datasets, bundled_specs
from brass_datasets.runner import BenchmarkRunner, RunOptions

SERVICE = "brass/cloth_disambiguation@1.0"


def _files(root: Path) -> list[str]:
    return [p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()]


def test_the_shipped_benchmark_is_complete_and_typed(tmp_path: Path) -> None:
    write_benchmark(tmp_path / "bench")
    write_articles(tmp_path / "articles")
    spec = parse_spec((tmp_path / "bench" / "benchmark.json").read_text(), BENCH_DATASET)
    assert spec == cloth_spec() == bundled_specs()[TASK]
    assert spec.data_mapping == {"articles": ARTICLES_DATASET}
    articles = article_names(tmp_path / "articles")
    assert len(articles) == 7
    assert read_params(tmp_path / "articles").lam > 0   # fitted, not the defaults' file
    cases = case_ids(_files(tmp_path / "bench"), BENCH_DATASET)
    assert len(cases) >= 21
    held_articles = set()
    for case in cases:
        folder = tmp_path / "bench" / CASES_FOLDER / case
        inputs = decode((folder / "inputs.msgpack").read_bytes(), Encoding.BINARY)
        truth = json.loads((folder / "truth.json").read_text())
        assert sorted(inputs) == ["candidate_articles", "contours", "heights"]
        assert sorted(inputs["candidate_articles"]) == articles
        assert truth["article"] in articles and len(truth["held"]) == 2
        held_articles.add(truth["article"])
    assert held_articles == set(articles)   # every test article is held in some run


def test_both_datasets_are_bundled() -> None:
    names = [b.dataset for b in bundled_datasets()]
    assert ARTICLES_DATASET in names and BENCH_DATASET in names


@pytest.mark.slow
def test_bench_run_over_the_bundled_datasets(platform: Any, tmp_path: Path) -> None:
    """``brass up`` registered both datasets; a run over three of the shipped cases scores
    each against its truth through the real service."""
    with platform.http() as http:
        for name in (ARTICLES_DATASET, BENCH_DATASET):
            assert http.get(f"/v1/datasets/{name}/latest").status_code == 200, name
    root = tmp_path / "subset"
    write_benchmark(root)
    keep = sorted((root / CASES_FOLDER).iterdir())[:3]
    for extra in sorted((root / CASES_FOLDER).iterdir())[3:]:
        shutil.rmtree(extra)
    platform.push_tree(root, "bench-tests/cloth_subset")
    options = RunOptions(service=SERVICE, dataset="bench-tests/cloth_subset",
                         work_dir=tmp_path / "work", concurrency=2, timeout_s=120,
                         submit=False)
    report = BenchmarkRunner(platform.client(), options).run()
    record = report.record
    assert record.cases == 3 and record.failed == 0, record.outcomes
    client = platform.connect(SERVICE, data_mapping={"articles": ARTICLES_DATASET})
    right = 0
    for folder, outcome in zip(keep, sorted(record.outcomes, key=lambda o: o.case),
                               strict=True):
        inputs = decode((folder / "inputs.msgpack").read_bytes(), Encoding.BINARY)
        truth = json.loads((folder / "truth.json").read_text())
        articles, *_ = client.disambiguate(**inputs)
        assert outcome.scores["article_accuracy"] == float(articles[0] == truth["article"])
        right += articles[0] == truth["article"]
    assert record.metrics["article_accuracy"] == pytest.approx(right / 3)
    assert record.metrics["success_rate"] == 1.0
