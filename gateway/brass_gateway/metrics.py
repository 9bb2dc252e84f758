"""Prometheus metrics of one gateway process: calls, latency and errors per service,
version and method, and the queue depth of each service version at scrape time."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector

LABELS = ("service", "version", "method")


class GatewayMetrics:
    def __init__(self, queue_depths: Callable[[], dict[str, tuple[int, int, int]]]) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.calls = Counter("brass_calls_total", "Calls answered, by status code",
                             (*LABELS, "status"), registry=self.registry)
        self.errors = Counter("brass_call_errors_total", "Calls answered with 4xx or 5xx",
                              (*LABELS, "status"), registry=self.registry)
        self.latency = Histogram("brass_call_duration_seconds", "Gateway time per call",
                                 LABELS, registry=self.registry,
                                 buckets=(.001, .0025, .005, .01, .025, .05, .1, .25, .5, 1,
                                          2.5, 5, 10, 30, 60))
        self.registry.register(_QueueCollector(queue_depths))
        self._children: dict[tuple[str, str, str, int], tuple[Any, Any, Any]] = {}

    def observe(self, service: str, version: str, method: str, status: int,
                seconds: float) -> None:
        key = (service, version, method, status)
        children = self._children.get(key)
        if children is None:  # labels() costs more than the increments: look it up once
            code = str(status)
            children = (self.calls.labels(service, version, method, code),
                        self.errors.labels(service, version, method, code)
                        if status >= 400 else None,
                        self.latency.labels(service, version, method))
            if len(self._children) < 100_000:
                self._children[key] = children
        children[0].inc()
        if children[1] is not None:
            children[1].inc()
        children[2].observe(seconds)


class _QueueCollector(Collector):
    def __init__(self, depths: Callable[[], dict[str, tuple[int, int, int]]]) -> None:
        self.depths = depths

    def collect(self) -> Iterable[GaugeMetricFamily]:
        families = {
            "in_flight": GaugeMetricFamily(
                "brass_queue_in_flight", "Calls this gateway sent and still awaits",
                labels=("service", "version")),
            "queued": GaugeMetricFamily(
                "brass_queue_depth", "Requests waiting in the stream for a worker",
                labels=("service", "version")),
            "running": GaugeMetricFamily(
                "brass_queue_running", "Requests delivered to a worker and not yet answered",
                labels=("service", "version")),
        }
        for service, values in sorted(self.depths().items()):
            name, _, version = service.partition("@")
            for family, value in zip(families.values(), values):
                family.add_metric((name, version), value)
        yield from families.values()
