"""Benchmark runs end to end: the bundled crop benchmark against the bundled filter through a
real gateway, failures kept in the denominator, resuming an interrupted run, and the
checks on submitted results."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from brass import PointCloud
from brass_datasets.benchmark import (
    BenchmarkSpec,
    MetricKind,
    MetricSpec,
    ValueOf,
    write_case,
    write_spec,
)
from brass_datasets.bundled import CROP_BENCH
from brass_datasets.cli import main as datasets_main
from brass_datasets.results import RESULTS_DATASET, ProtocolResult
from brass_datasets.runner import BenchmarkRunner, RunOptions, submit_result

FILTER = "brass/pointcloud_filter@1.0"


def _failing_benchmark(platform: Any, tmp_path: Path) -> str:
    """Three crop cases of a test task; the middle one has box_min > box_max, which the
    filter refuses with a 422."""
    spec = BenchmarkSpec(task="crop-with-failures", method="crop", primary_metric="kept_exact",
                         metrics=[MetricSpec(name="kept_exact", kind=MetricKind.EXACT_MATCH,
                                             output="point_cloud", of=ValueOf.POINT_COUNT,
                                             truth="kept"),
                                  MetricSpec(name="success_rate",
                                             kind=MetricKind.SUCCESS_RATE)])
    root = tmp_path / "bench"
    write_spec(root, spec)
    xyz = np.array([[0, 0, 0], [0.5, 0.5, 0.5], [2, 2, 2]], dtype=np.float32)
    for case, (low, high, kept) in enumerate([([-1] * 3, [1] * 3, 2), ([1] * 3, [-1] * 3, 0),
                                              ([-1] * 3, [0.1] * 3, 1)]):
        write_case(root, f"c{case}", {"point_cloud": ("PointCloud", PointCloud(xyz=xyz)),
                                      "box_min": ("Vector", low), "box_max": ("Vector", high),
                                      "organized": ("Bool", False)}, {"kept": kept})
    version = platform.push_tree(root, "bench-tests/crop_with_failures")
    return f"bench-tests/crop_with_failures@{version}"


def _runner(platform: Any, tmp_path: Path, dataset: str, **kwargs: Any) -> BenchmarkRunner:
    options = RunOptions(service=FILTER, dataset=dataset, work_dir=tmp_path / "work", **kwargs)
    return BenchmarkRunner(platform.client(), options)


def test_bundled_benchmark_runs_out_of_the_box(platform: Any, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("BRASS_TOKEN", platform.token)
    monkeypatch.setenv("BRASS_HOME", str(tmp_path))  # the run's journal and dataset copy
    code = datasets_main(["bench", "run", "--service", FILTER, "--dataset", CROP_BENCH,
                          "--metric", "kept_exact", "--metric", "kept_abs_error", "-q",
                          "--concurrency", "3"], platform.url)
    out = capsys.readouterr().out
    assert code == 0, out
    assert "12 cases, 0 failed" in out and "brass/pointcloud_filter@1.0.0" in out
    with platform.http() as http:
        results = http.get(f"/v1/datasets/{RESULTS_DATASET}/latest").json()
        stored = [p for p in results["files"] if p.startswith("results/pointcloud-crop/")]
        assert stored
        record = http.get(f"/v1/datasets/{RESULTS_DATASET}/latest/files/{stored[-1]}").json()
    result = record["result"]
    assert result["metrics"] == {"kept_exact": 1.0, "kept_abs_error": 0.0}
    assert result["service_version"] == "1.0.0" and result["dataset_version"] >= 1
    assert len(result["outcomes"]) == 12 and all(o["ok"] for o in result["outcomes"])
    assert result["latency"]["count"] == 12
    assert 0 < result["latency"]["p50_ms"] <= result["latency"]["p99_ms"]
    assert result["machine"]["gateway"] == platform.url
    assert datasets_main(["bench", "leaderboard", "pointcloud-crop"], platform.url) == 0
    assert "brass/pointcloud_filter@1.0.0" in capsys.readouterr().out


def test_failed_cases_stay_in_the_denominator(platform: Any, tmp_path: Path) -> None:
    dataset = _failing_benchmark(platform, tmp_path)
    report = _runner(platform, tmp_path, dataset, concurrency=2).run()
    record = report.record
    assert (record.cases, record.failed) == (3, 1)
    assert record.metrics == {"kept_exact": pytest.approx(2 / 3),
                              "success_rate": pytest.approx(2 / 3)}
    failed = next(o for o in record.outcomes if not o.ok)
    assert failed.case == "c1" and failed.error is not None
    assert failed.error.type == "ValidationError" and failed.error.status == 422
    assert "box_min" in failed.error.message
    assert report.stored is not None
    with platform.http() as http:
        board = http.get("/v1/leaderboards/crop-with-failures").json()
    entry = next(e for e in board["entries"] if e["id"] == report.stored["id"])
    assert (entry["cases"], entry["failed"], entry["value"]) == (3, 1, pytest.approx(2 / 3))


def test_an_interrupted_run_resumes(platform: Any, tmp_path: Path) -> None:
    calls: list[int] = []

    def stop_after_two(done: int, total: int) -> None:
        calls.append(done)
        if done == 2:
            raise KeyboardInterrupt

    first = _runner(platform, tmp_path, CROP_BENCH, concurrency=1, submit=False)
    first.on_progress = stop_after_two
    with pytest.raises(KeyboardInterrupt):
        first.run()
    resumed: list[int] = []
    second = _runner(platform, tmp_path, CROP_BENCH, concurrency=1, submit=False)
    second.on_progress = lambda done, total: resumed.append(done)
    report = second.run()
    # the case in flight when the interruption came may finish first: 2 or 3 are kept
    assert 2 <= report.resumed < 12
    assert resumed[0] == report.resumed and resumed[-1] == 12
    assert len(resumed) == 1 + 12 - report.resumed  # only the missing cases were called
    assert report.record.cases == 12 and report.record.metrics["kept_exact"] == 1.0
    fresh = _runner(platform, tmp_path, CROP_BENCH, resume=False, submit=False).run()
    assert fresh.resumed == 0


def _valid_record(platform: Any, tmp_path: Path) -> Any:
    return _runner(platform, tmp_path, CROP_BENCH, submit=False).run().record


def test_results_for_things_that_do_not_exist_are_rejected(platform: Any,
                                                           tmp_path: Path) -> None:
    from brass import NotFound, ValidationError

    record = _valid_record(platform, tmp_path)
    client = platform.client()
    with pytest.raises(NotFound, match="9.9.9"):
        submit_result(client, record.model_copy(update={"service_version": "9.9.9"}))
    with pytest.raises(NotFound, match="pointcloud_crop_bench@999"):
        submit_result(client, record.model_copy(update={"dataset_version": 999}))
    with pytest.raises(ValidationError) as caught:
        submit_result(client, record.model_copy(update={"metrics": {"accuracy": 1.0}}))
    assert caught.value.status == 422
    assert "['kept_exact', 'removed_exact', 'kept_abs_error', 'success_rate']" in \
        caught.value.message
    dropped = record.model_copy(update={"outcomes": record.outcomes[1:], "cases": 11})
    with pytest.raises(ValidationError, match="every case, failed or not"):
        submit_result(client, dropped)
    inflated = record.model_copy(update={"metrics": {**record.metrics, "kept_exact": 1.5}})
    with pytest.raises(ValidationError, match="not the mean"):
        submit_result(client, inflated)
    with platform.http() as http:
        answer = http.get("/v1/leaderboards/pointcloud-crop", params={"metric": "speed"})
        assert answer.status_code == 422
        assert answer.json()["error"]["details"]["metrics"][0] == "kept_exact"
        assert http.get("/v1/leaderboards/no-such-task").status_code == 404
        anonymous = http.post("/v1/leaderboards/pointcloud-crop/results",
                              json=record.model_dump(mode="json"),
                              headers={"authorization": ""})
        assert anonymous.status_code == 401


def test_physical_protocol_results_carry_evidence(platform: Any) -> None:
    from brass import ValidationError

    client = platform.client()
    result = ProtocolResult(task="table-setting", protocol_version="1.0.0",
                            executor="test lab, UR5 + Robotiq 2F-85",
                            metrics={"objects_in_place": 5.2, "completion_time_s": 312.0},
                            trials=5, evidence=[{"kind": "photo",
                                                 "url": "https://example.org/run1.jpg"}])
    stored = submit_result(client, result)
    with platform.http() as http:
        board = http.get("/v1/leaderboards/table-setting").json()
    assert board["metric"] == "objects_in_place"
    assert any(e["id"] == stored["id"] and e["dataset"] == "table-setting@1.0.0"
               for e in board["entries"])
    with pytest.raises(ValidationError, match=r"asks for evidence \['video', 'data'\]"):
        submit_result(client, result.model_copy(update={"task": "pour-pitcher-to-mug",
                                                        "metrics": {"spilled_ml": 3.0}}))
    with pytest.raises(ValidationError, match="objects_in_place"):
        submit_result(client, result.model_copy(update={"metrics": {"style": 10.0}}))
