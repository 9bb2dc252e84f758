"""The benchmark runner: call a service on every case of a benchmark dataset through the
gateway, score it, and submit the result record (``brass bench run``).

Everything goes through the gateway's public API, so any service, in any language, is
measured the same way: the dataset is pulled like any dataset, each case is one ordinary
call of the spec's method (``concurrency`` in flight), and the record is posted to
``POST /v1/leaderboards/{task}/results``, which checks it and stores it in the results
dataset. Outcomes are journaled as they finish, so an interrupted run resumes where it
stopped. A case whose call fails is recorded with its error and scores each metric's
failure value.
"""

from __future__ import annotations

import json
import os
import platform
import socket
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from brass import BrassError, Client, DatasetRef, Encoding, ServiceRef, Version, decode
from brass._client import MethodProxy, ServiceProxy
from brass._config import BrassHome
from brass._dataset_transfer import DatasetTransfer

from .benchmark import (
    BENCHMARK_FILE,
    CASES_FOLDER,
    INPUTS_FILE,
    TRUTH_FILE,
    BenchmarkSpec,
    MetricSpec,
    case_ids,
    parse_spec,
)
from .errors import BenchmarkError
from .journal import RunJournal, run_key
from .metrics import aggregate, case_counts, score_case
from .results import CaseError, CaseOutcome, LatencySummary, MachineInfo, ServiceResult

ProgressHook = Callable[[int, int], None]   # (cases done, cases in all)


@dataclass
class RunOptions:
    service: str                            # ns/name[@version]
    dataset: str                            # ns/bench[@version]
    metrics: list[str] | None = None        # default: all of the spec's
    concurrency: int = 4
    timeout_s: float = 60.0
    resume: bool = True
    retry_failed: bool = False
    submit: bool = True
    work_dir: Path = field(default_factory=lambda: BrassHome.from_env().cache / "bench")


@dataclass
class RunReport:
    record: ServiceResult
    spec: BenchmarkSpec
    resumed: int                            # cases taken from the journal
    stored: dict[str, Any] | None           # the server's answer to the submission


def latency_summary(latencies_ms: list[float]) -> LatencySummary | None:
    if not latencies_ms:
        return None
    values = np.asarray(latencies_ms, dtype=np.float64)
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return LatencySummary(count=len(values), mean_ms=float(values.mean()), p50_ms=float(p50),
                          p90_ms=float(p90), p99_ms=float(p99), max_ms=float(values.max()))


def machine_info(gateway: str) -> MachineInfo:
    return MachineInfo(hostname=socket.gethostname(), platform=platform.platform(),
                       python=sys.version.split()[0], cpus=os.cpu_count() or 1,
                       gateway=gateway)


def _failed_counts(pooled: list[MetricSpec], truth: dict[str, Any]) -> dict[str, list[int]]:
    """A failed case's set-metric counts: it answered nothing, its truths still count (a
    truth.json without the metric's key leaves the metric out, and the run's aggregate
    names the case)."""
    out = {}
    for metric in pooled:
        try:
            out[metric.name] = case_counts(metric, None, truth)
        except BenchmarkError:
            continue
    return out


def _case_error(exc: BaseException) -> CaseError:
    if isinstance(exc, BrassError):
        return CaseError(type=type(exc).__name__, status=exc.status, message=exc.message)
    return CaseError(type=type(exc).__name__, status=500, message=str(exc))


class BenchmarkRunner:
    def __init__(self, client: Client, options: RunOptions,
                 on_progress: ProgressHook | None = None) -> None:
        self.client = client
        self.options = options
        self.on_progress = on_progress

    # -- the dataset
    def _dataset(self) -> tuple[DatasetRef, dict[str, Any]]:
        ref = DatasetRef.parse(self.options.dataset)
        manifest = self.client.get_json(f"/v1/datasets/{ref.namespace}/{ref.name}/"
                                        f"{ref.selector}")
        return ref, manifest

    def _local_copy(self, ref: DatasetRef, version: int) -> Path:
        folder = self.options.work_dir / "datasets" / ref.namespace / ref.name / str(version)
        DatasetTransfer(self.client, progress=False).pull(f"{ref.qualified_name}@{version}",
                                                          folder)
        return folder

    # -- one case
    def _run_case(self, method: MethodProxy, spec: BenchmarkSpec, metrics: list[MetricSpec],
                  folder: Path, case: str) -> CaseOutcome:
        case_dir = folder / CASES_FOLDER / case
        inputs = decode((case_dir / INPUTS_FILE).read_bytes(), Encoding.BINARY)
        truth = json.loads((case_dir / TRUTH_FILE).read_text())
        pooled = [m for m in metrics if m.kind.pooled]
        if not isinstance(inputs, dict):
            return CaseOutcome(case=case, ok=False, counts=_failed_counts(pooled, truth),
                               error=CaseError(type="BenchmarkError", status=422,
                                               message=f"{INPUTS_FILE} holds "
                                               f"{type(inputs).__name__}, not a map of inputs"))
        service = method.service
        started = time.perf_counter()
        try:
            response = service.client.call(service.ref, spec.method, inputs,
                                           spec.data_mapping or None, self.options.timeout_s)
            latency_ms = (time.perf_counter() - started) * 1000
            result = method.result_of(decode(response.content, service.client.encoding),
                                      response.status_code,
                                      response.headers.get("x-brass-version"))
            scores = {m.name: score_case(m, result.outputs, truth) for m in metrics}
            counts = {m.name: case_counts(m, result.outputs, truth) for m in pooled}
        except Exception as exc:  # every failure is an outcome, whatever raised it
            return CaseOutcome(case=case, ok=False, error=_case_error(exc),
                               counts=_failed_counts(pooled, truth),
                               latency_ms=(time.perf_counter() - started) * 1000)
        return CaseOutcome(case=case, ok=True, latency_ms=latency_ms, scores=scores,
                           counts=counts, worker=result.meta.get("worker"))

    # -- the run
    def run(self) -> RunReport:
        options = self.options
        started = time.time()
        proxy = ServiceProxy(self.client, ServiceRef.parse(options.service), None)
        version = proxy.manifest.version
        proxy.ref = proxy.ref.pinned(Version.parse(version))  # every case hits the same version
        ref, manifest = self._dataset()
        where = f"{manifest['dataset']}@{manifest['version']}"
        files = manifest["files"]
        if BENCHMARK_FILE not in files:
            raise BenchmarkError(f"{where} is not a benchmark dataset: it has no "
                                 f"{BENCHMARK_FILE}")
        cases = case_ids(list(files), where)
        folder = self._local_copy(ref, int(manifest["version"]))
        spec = parse_spec((folder / BENCHMARK_FILE).read_bytes(), where)
        selected = spec.select(options.metrics)
        method = getattr(proxy, spec.method, None)
        if not isinstance(method, MethodProxy):
            names = [m.name for m in proxy.manifest.methods]
            raise BenchmarkError(f"task {spec.task!r} calls method {spec.method!r}, which "
                                 f"{proxy.ref} does not have; it has {names}")
        journal = RunJournal(options.work_dir / "runs" / (run_key(
            proxy.ref.qualified_name, version, spec.method, ref.qualified_name,
            int(manifest["version"])) + ".jsonl"))
        if not options.resume:
            journal.clear()
        done = {c: o for c, o in journal.load().items()
                if c in cases and (o.ok or not options.retry_failed)}
        resumed = len(done)
        pending = [c for c in cases if c not in done]
        lock = threading.Lock()

        def finish(case: str) -> None:
            outcome = self._run_case(method, spec, list(spec.metrics), folder, case)
            journal.append(outcome)
            with lock:
                done[case] = outcome
                if self.on_progress:
                    self.on_progress(len(done), len(cases))

        if self.on_progress:
            self.on_progress(len(done), len(cases))
        pool = ThreadPoolExecutor(max(1, options.concurrency))
        try:
            for future in [pool.submit(finish, c) for c in pending]:
                future.result()
        finally:  # on an interruption, cases not yet started stay for the resumed run
            pool.shutdown(wait=True, cancel_futures=True)
        outcomes = [done[c] for c in cases]
        record = ServiceResult(
            task=spec.task, service=proxy.ref.qualified_name, service_version=version,
            method=spec.method, dataset=ref.qualified_name,
            dataset_version=int(manifest["version"]),
            metrics={m.name: aggregate(m, outcomes) for m in selected},
            cases=len(outcomes), failed=sum(not o.ok for o in outcomes), outcomes=outcomes,
            latency=latency_summary([o.latency_ms for o in outcomes
                                     if o.ok and o.latency_ms is not None]),
            machine=machine_info(self.client.url), started=started, finished=time.time(),
            concurrency=options.concurrency)
        stored = submit_result(self.client, record) if options.submit else None
        return RunReport(record, spec, resumed, stored)


def submit_result(client: Client, record: ServiceResult | Any) -> dict[str, Any]:
    """Post a result record; the server checks it and stores it in the results dataset."""
    response = client._send("POST", f"/v1/leaderboards/{record.task}/results",
                            json=record.model_dump(mode="json"))
    return dict(response.json())
