"""The leaderboard routes, mounted in the gateway by ``brass up`` (``leaderboard_router``).

- ``POST /v1/leaderboards/{task}/results``: submit a result (``results.Submission``). A
  service result must name a service version the catalog has and a dataset version the
  store has, whose ``benchmark.json`` defines ``task`` and every metric reported; it must
  hold one outcome per case of that dataset (failures included) and metric values that
  are the means of those outcomes. A protocol result must name a bundled protocol and
  its version, report only the scoring rule's metrics and carry the evidence it asks
  for. Stored in the results dataset; a metric not defined for the task is a 422 naming
  the task's metrics.
- ``GET /v1/leaderboards``: the tasks; ``GET /v1/leaderboards/{task}[?metric=M]``: the
  ranked leaderboard.
- ``GET /leaderboards/{task}[?metric=M]``: the same as a web page with the plot;
  ``GET /leaderboards/{task}/plot.svg``: the plot alone.

Reading leaderboards needs no token (they are public, like a paper's tables, and a browser
opens the page); submitting needs one with the ``dataset-write`` scope.
"""

from __future__ import annotations

import math
import secrets
import time
from typing import Any

from fastapi import APIRouter, Request, Response
from fastapi.responses import HTMLResponse
from starlette.concurrency import run_in_threadpool

from brass import NotFound
from brass._references import DatasetRef, ServiceRef
from brass_registry.identity import Action, authorize

from .benchmark import BENCHMARK_FILE, BenchmarkSpec, case_ids, parse_spec
from .bundled import bundled_specs
from .errors import BenchmarkError
from .leaderboard import Leaderboard, build_leaderboard
from .metrics import aggregate
from .page import leaderboard_html
from .plot import metric_plot_svg
from .protocol import bundled_protocols
from .results import (
    RESULTS_DATASET,
    MetricInfo,
    ProtocolResult,
    ServiceResult,
    StoredResult,
    Submission,
)
from .results_store import ResultsStore

TOLERANCE = 1e-9


def spec_metrics(spec: BenchmarkSpec) -> list[MetricInfo]:
    """The spec's metrics, the primary first."""
    ordered = sorted(spec.metrics, key=lambda m: m.name != spec.primary_metric)
    return [MetricInfo(name=m.name, direction=m.direction, description=m.description)
            for m in ordered]


def _undefined(task: str, reported: dict[str, float], defined: list[str]) -> None:
    unknown = sorted(set(reported) - set(defined))
    if unknown:
        raise BenchmarkError(f"metric(s) {unknown} are not defined for task {task!r}; its "
                             f"metrics are {defined}", metrics=defined)
    if not reported:
        raise BenchmarkError(f"the result reports no metric; task {task!r} has {defined}",
                             metrics=defined)


def _benchmark_spec(store: Any, result: ServiceResult) -> tuple[BenchmarkSpec, list[str]]:
    ref = DatasetRef.parse(f"{result.dataset}@{result.dataset_version}")
    try:
        version = store.resolve(ref)
    except NotFound as exc:
        raise NotFound(f"the result names dataset {ref}, which does not exist "
                       f"({exc.message})") from None
    entry = version.files.get(BENCHMARK_FILE)
    if entry is None:
        raise BenchmarkError(f"{ref} is not a benchmark dataset: it has no {BENCHMARK_FILE}")
    spec = parse_spec(store.blobs.read(entry.blob, f"{ref}: {BENCHMARK_FILE}"), str(ref))
    return spec, case_ids(list(version.files), str(ref))


def check_service_result(store: Any, task: str, result: ServiceResult) -> list[MetricInfo]:
    spec, cases = _benchmark_spec(store, result)
    where = f"{result.dataset}@{result.dataset_version}"
    if spec.task != task:
        raise BenchmarkError(f"{where} is a benchmark of task {spec.task!r}, not {task!r}")
    if result.method != spec.method:
        raise BenchmarkError(f"task {task!r} calls {spec.method!r}, the result {result.method!r}")
    _undefined(task, result.metrics, spec.metric_names)
    seen = [o.case for o in result.outcomes]
    if sorted(seen) != cases or result.cases != len(cases):
        raise BenchmarkError(f"the result has {len(seen)} outcome(s) for {where}'s "
                             f"{len(cases)} case(s): every case, failed or not, must be in "
                             "it", missing=sorted(set(cases) - set(seen))[:20])
    if result.failed != sum(not o.ok for o in result.outcomes):
        raise BenchmarkError("'failed' differs from the failed outcomes")
    for metric in spec.select(list(result.metrics)):
        expected = aggregate(metric, result.outcomes)
        if not math.isclose(result.metrics[metric.name], expected, rel_tol=TOLERANCE,
                            abs_tol=TOLERANCE):
            raise BenchmarkError(f"metric {metric.name!r}: {result.metrics[metric.name]} is "
                                 f"not the mean of the outcomes' scores ({expected})")
    return spec_metrics(spec)


def protocol_metrics(task: str) -> list[MetricInfo] | None:
    protocol = bundled_protocols().get(task)
    if protocol is None:
        return None
    rule = protocol.scoring_rule
    ordered = sorted(rule.metrics, key=lambda m: m.name != rule.primary_metric)
    return [MetricInfo(name=m.name, direction=m.direction, description=m.description)
            for m in ordered]


def check_protocol_result(task: str, result: ProtocolResult) -> list[MetricInfo]:
    protocol = bundled_protocols().get(task)
    if protocol is None:
        raise NotFound(f"no task protocol {task!r}; protocols: {sorted(bundled_protocols())}")
    if result.protocol_version != protocol.version:
        raise NotFound(f"protocol {task!r} has no version {result.protocol_version!r}; it "
                       f"has {protocol.version}")
    _undefined(task, result.metrics, [m.name for m in protocol.scoring_rule.metrics])
    given = {e.kind for e in result.evidence}
    lacking = [k.value for k in protocol.scoring_rule.evidence if k not in given]
    if lacking:
        raise BenchmarkError(f"protocol {task!r} asks for evidence {lacking} too",
                             missing=lacking)
    return protocol_metrics(task) or []


def leaderboard_router(store: Any, results_dataset: str = RESULTS_DATASET) -> APIRouter:
    """The routes over ``store`` (the registry's ``DatasetStore``)."""
    router = APIRouter(tags=["leaderboards"])
    results = ResultsStore(store, results_dataset)

    def gateway(request: Request) -> Any:
        return request.app.state.brass

    def known_metrics(task: str, stored: list[StoredResult]) -> list[MetricInfo]:
        if stored:
            return stored[-1].task_metrics
        from_protocol = protocol_metrics(task)
        if from_protocol is not None:
            return from_protocol
        spec = bundled_specs().get(task)
        if spec is not None:
            return spec_metrics(spec)
        raise NotFound(f"no leaderboard for task {task!r}; tasks: {all_tasks()}")

    def all_tasks() -> list[str]:
        return sorted(set(results.tasks()) | set(bundled_protocols()) | set(bundled_specs()))

    async def board(task: str, metric: str | None) -> Leaderboard:
        stored = await run_in_threadpool(results.for_task, task)
        return build_leaderboard(task, known_metrics(task, stored), stored, metric)

    @router.post("/v1/leaderboards/{task}/results", summary="Submit a benchmark result")
    async def submit(task: str, body: Submission, request: Request) -> dict[str, Any]:
        identity = authorize(await gateway(request).identify(
            request.headers.get("authorization")), Action.DATASET_WRITE, results_dataset)
        if body.task != task:
            raise BenchmarkError(f"the result is for task {body.task!r}, posted to {task!r}")
        if isinstance(body, ServiceResult):
            ref = ServiceRef.parse(f"{body.service}@{body.service_version}")
            if not ref.is_exact:
                raise BenchmarkError(f"service_version {body.service_version!r}: give the "
                                     "exact version that ran (1.2.3)")
            # NotFound for an unknown version, or a private service the submitter cannot see
            await gateway(request).catalog.resolve(ref, identity)
            metrics = await run_in_threadpool(check_service_result, store, task, body)
        else:
            metrics = check_protocol_result(task, body)
        stored = StoredResult(id=secrets.token_hex(8), submitted_at=time.time(),
                              submitted_by=identity.name, task_metrics=metrics, result=body)
        version = await run_in_threadpool(results.add, stored)
        ranked = await board(task, None)
        rank = next((e.rank for e in ranked.entries if e.id == stored.id), None)
        return {"id": stored.id, "task": task, "results_dataset":
                f"{results_dataset}@{version}", "rank": rank, "metric": ranked.metric}

    @router.get("/v1/leaderboards", summary="The tasks that have leaderboards")
    async def tasks() -> dict[str, Any]:
        return {"tasks": await run_in_threadpool(all_tasks)}

    @router.get("/v1/leaderboards/{task}", summary="A task's leaderboard")
    async def leaderboard(task: str, metric: str | None = None) -> dict[str, Any]:
        return (await board(task, metric)).to_json()

    @router.get("/leaderboards/{task}", response_class=HTMLResponse,
                summary="A task's leaderboard as a web page")
    async def page(task: str, metric: str | None = None) -> HTMLResponse:
        return HTMLResponse(leaderboard_html(await board(task, metric)))

    @router.get("/leaderboards/{task}/plot.svg", summary="The metric per submission")
    async def plot(task: str, metric: str | None = None) -> Response:
        return Response(metric_plot_svg(await board(task, metric)),
                        media_type="image/svg+xml")

    return router
