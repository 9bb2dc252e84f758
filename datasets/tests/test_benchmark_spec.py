"""BenchmarkSpec, scoring and ranking, without a platform."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import brass_datasets
from brass import Encoding, PointCloud, decode
from brass_datasets.benchmark import (
    MetricKind,
    MetricSpec,
    ValueOf,
    case_ids,
    parse_spec,
)
from brass_datasets.bundled import bundled_specs, crop_spec, write_crop_benchmark
from brass_datasets.errors import BenchmarkError
from brass_datasets.leaderboard import build_leaderboard
from brass_datasets.metrics import aggregate, case_counts, score_case
from brass_datasets.page import leaderboard_html
from brass_datasets.plot import metric_plot_svg
from brass_datasets.protocol import Direction
from brass_datasets.results import CaseOutcome, MetricInfo, ProtocolResult, StoredResult

KEPT = MetricSpec(name="kept", kind=MetricKind.EXACT_MATCH, output="point_cloud",
                  of=ValueOf.POINT_COUNT, truth="kept")
ERROR = MetricSpec(name="err", kind=MetricKind.ABSOLUTE_ERROR, output="removed", truth="removed",
                   failure_value=100.0)


def test_public_names_are_sorted_and_importable() -> None:
    assert brass_datasets.__all__ == sorted(brass_datasets.__all__)
    assert all(hasattr(brass_datasets, name) for name in brass_datasets.__all__)


def test_scores_of_one_case() -> None:
    cloud = PointCloud(xyz=np.array([[0, 0, 0], [np.nan, 0, 0], [1, 1, 1]], dtype=np.float32))
    outputs = {"point_cloud": cloud, "removed": 4}
    assert score_case(KEPT, outputs, {"kept": 2}) == 1.0
    assert score_case(KEPT, outputs, {"kept": 3}) == 0.0
    assert score_case(ERROR, outputs, {"removed": 7}) == 3.0
    with pytest.raises(BenchmarkError, match="truth.json has no 'kept'"):
        score_case(KEPT, outputs, {"count": 2})
    with pytest.raises(BenchmarkError, match="no output 'point_cloud'"):
        score_case(KEPT, {"removed": 1}, {"kept": 2})


def _outcomes(scores: list[float | None], name: str) -> list[CaseOutcome]:
    return [CaseOutcome(case=f"{i:03d}", ok=s is not None,
                        scores={} if s is None else {name: s}) for i, s in enumerate(scores)]


def test_failures_count_in_the_mean() -> None:
    assert aggregate(KEPT, _outcomes([1.0, None, 1.0, 0.0], "kept")) == 0.5
    assert aggregate(ERROR, _outcomes([0.0, None], "err")) == 50.0
    assert ERROR.direction is Direction.LOWER_IS_BETTER


LABELS = {kind: MetricSpec(name=kind.value, kind=kind, output="labels", truth="labels")
          for kind in (MetricKind.PRECISION, MetricKind.RECALL, MetricKind.F_SCORE)}


def test_set_metrics_compare_lists_as_multisets() -> None:
    f_score = LABELS[MetricKind.F_SCORE]
    # two bananas found where the scene has one: one match, one false positive
    assert case_counts(f_score, {"labels": ["banana", "banana", "mug"]},
                       {"labels": ["banana", "mug", "pear"]}) == [2, 3, 3]
    assert case_counts(f_score, None, {"labels": ["a", "b"]}) == [0, 0, 2]
    assert score_case(LABELS[MetricKind.PRECISION], {"labels": ["a", "x"]},
                      {"labels": ["a"]}) == 0.5
    assert score_case(LABELS[MetricKind.RECALL], {"labels": []}, {"labels": []}) == 1.0
    with pytest.raises(BenchmarkError, match="output 'labels' is str, not a list"):
        case_counts(f_score, {"labels": "a"}, {"labels": ["a"]})


def test_set_metrics_pool_counts_over_cases_and_failures_keep_their_truths() -> None:
    names = ["precision", "recall", "f_score"]
    outcomes = [CaseOutcome(case="a", ok=True, counts={n: [2, 2, 2] for n in names}),
                CaseOutcome(case="b", ok=True, counts={n: [0, 1, 0] for n in names}),
                CaseOutcome(case="c", ok=False, counts={n: [0, 0, 2] for n in names})]
    assert aggregate(LABELS[MetricKind.PRECISION], outcomes) == pytest.approx(2 / 3)
    assert aggregate(LABELS[MetricKind.RECALL], outcomes) == pytest.approx(2 / 4)
    assert aggregate(LABELS[MetricKind.F_SCORE], outcomes) == pytest.approx(4 / 7)
    with pytest.raises(BenchmarkError, match=r"case\(s\) \['d'\] have no counts"):
        aggregate(LABELS[MetricKind.RECALL], [*outcomes, CaseOutcome(case="d", ok=True)])


def test_first_item_of_a_list_output() -> None:
    top = MetricSpec(name="top", kind=MetricKind.EXACT_MATCH, output="articles",
                     of=ValueOf.FIRST, truth="article")
    assert score_case(top, {"articles": ["towel", "skirt"]}, {"article": "towel"}) == 1.0
    assert score_case(top, {"articles": []}, {"article": "towel"}) == 0.0


def test_spec_validation_names_the_problem() -> None:
    with pytest.raises(ValueError, match="needs 'failure_value'"):
        MetricSpec(name="e", kind=MetricKind.ABSOLUTE_ERROR, output="a", truth="b")
    with pytest.raises(ValueError, match="no 'of', and no 'failure_value'"):
        MetricSpec(name="p", kind=MetricKind.PRECISION, output="a", truth="b",
                   of=ValueOf.LENGTH)
    with pytest.raises(BenchmarkError, match="benchmark.json: Value error, primary_metric 'x'"):
        parse_spec(crop_spec().model_copy(update={"primary_metric": "x"}).model_dump_json(),
                   "t@1")
    with pytest.raises(BenchmarkError, match="field 'metrics': Field required"):
        parse_spec('{"task": "t1", "method": "m", "primary_metric": "a"}', "t@1")
    with pytest.raises(BenchmarkError, match=r"its metrics are \['kept_exact'"):
        crop_spec().select(["kept_exact", "speed"])
    with pytest.raises(BenchmarkError, match=r"case\(s\) \['b'\] lack"):
        case_ids(["cases/a/inputs.msgpack", "cases/a/truth.json", "cases/b/truth.json"], "t")


def test_crop_benchmark_files(tmp_path: Path) -> None:
    spec = write_crop_benchmark(tmp_path)
    assert spec == bundled_specs()["pointcloud-crop"]
    files = [p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()]
    cases = case_ids(files, "crop")
    assert len(cases) == 12
    inputs = decode((tmp_path / "cases/011/inputs.msgpack").read_bytes(), Encoding.BINARY)
    assert sorted(inputs) == ["box_max", "box_min", "organized", "point_cloud"]
    assert inputs["organized"] is True and inputs["point_cloud"]["xyz"].shape == (48, 64, 3)
    again = tmp_path / "again"
    write_crop_benchmark(again)  # deterministic: the registered dataset does not churn
    assert (again / "cases/003/inputs.msgpack").read_bytes() == \
        (tmp_path / "cases/003/inputs.msgpack").read_bytes()


def _stored(i: int, executor: str, value: float) -> StoredResult:
    result = ProtocolResult(task="table-setting", protocol_version="1.0.0", executor=executor,
                            metrics={"objects_in_place": value}, trials=5,
                            evidence=[{"kind": "photo", "url": "x"}])
    return StoredResult(id=f"r{i}", submitted_at=float(i), submitted_by="t",
                        task_metrics=[], result=result)


def test_ranking_keeps_each_submitters_best() -> None:
    metrics = [MetricInfo(name="objects_in_place", direction=Direction.HIGHER_IS_BETTER)]
    stored = [_stored(0, "lab A", 3), _stored(1, "lab B", 5), _stored(2, "lab A", 6),
              _stored(3, "lab C", 5)]
    board = build_leaderboard("table-setting", metrics, stored)
    assert [(e.rank, e.submitter, e.value) for e in board.entries] == [
        (1, "lab A", 6), (2, "lab B", 5), (3, "lab C", 5)]
    assert [s.id for s in board.submissions] == ["r0", "r1", "r2", "r3"]
    lower = [MetricInfo(name="objects_in_place", direction=Direction.LOWER_IS_BETTER)]
    assert build_leaderboard("t", lower, stored).entries[0].submitter == "lab A"
    assert build_leaderboard("t", lower, stored).entries[0].value == 3
    with pytest.raises(BenchmarkError, match=r"its metrics are \['objects_in_place'\]"):
        build_leaderboard("table-setting", metrics, stored, "speed")
    svg = ET.fromstring(metric_plot_svg(board))
    assert len(svg.findall("{http://www.w3.org/2000/svg}circle")) == 4
    html = leaderboard_html(board)
    assert html.count('<tr class="entry"') == 3 and "lab B" in html
    empty = leaderboard_html(build_leaderboard("table-setting", metrics, []))
    assert "no results yet" in empty
    ET.fromstring(metric_plot_svg(build_leaderboard("table-setting", metrics, [])))


def test_bundled_benchmarks_register_once(tmp_path: Path) -> None:
    from brass._references import DatasetRef
    from brass_datasets.bundled import CROP_BENCH, bundled_datasets, register_bundled_benchmarks
    from brass_registry.datasets import open_dataset_store

    store = open_dataset_store(tmp_path / "datasets")
    quick = [b.dataset for b in bundled_datasets() if not b.deferred]
    assert register_bundled_benchmarks(store) == quick  # the deferred ones: test_deferred.py
    assert CROP_BENCH in quick
    assert register_bundled_benchmarks(store) == []  # a second 'brass up' adds no version
    version = store.resolve(DatasetRef.parse(CROP_BENCH))
    assert version.version == 1 and len(case_ids(list(version.files), CROP_BENCH)) == 12
