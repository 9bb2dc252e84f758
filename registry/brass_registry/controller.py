"""The replica controller: reconciles the desired number of replicas of each service
version (a Redis hash, so any registry API call can change it) with the replicas running,
restarting crashed ones."""

from __future__ import annotations

import logging
import threading
from typing import Any

from brass import _keys
from brass._manifest import RuntimeKind, ServiceManifest

from .runtimes import Replica, Runtime

log = logging.getLogger("brass.controller")


class ReplicaController:
    def __init__(self, redis: Any, runtimes: dict[RuntimeKind, Runtime],
                 interval_s: float = 0.5) -> None:
        self.redis = redis  # a sync redis.Redis
        self.runtimes = runtimes
        self.interval_s = interval_s
        self.replicas: dict[str, list[Replica]] = {}
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def set_desired(self, manifest: ServiceManifest, count: int) -> None:
        if manifest.runtime.kind not in self.runtimes:
            raise ValueError(f"no {manifest.runtime.kind.value} runtime on this registry")
        service = f"{manifest.qualified_name}@{manifest.version}"
        self.redis.hset(_keys.DESIRED_REPLICAS, service, count)
        with self._lock:  # this version only, so its runtime's errors reach the caller
            self._reconcile_one(service, count)

    def desired(self) -> dict[str, int]:
        return {k.decode(): int(v) for k, v in self.redis.hgetall(_keys.DESIRED_REPLICAS).items()}

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="controller", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.reconcile()
            except Exception:
                log.exception("reconcile failed; retrying")

    def reconcile(self) -> None:
        with self._lock:
            for service, count in self.desired().items():
                try:
                    self._reconcile_one(service, count)
                except Exception:  # one version's runtime failing must not stall the rest
                    log.exception("reconciling %s failed; retrying", service)

    def _reconcile_one(self, service: str, count: int) -> None:
        replicas = self.replicas.setdefault(service, [])
        dead = [r for r in replicas if not r.alive()]
        if not dead and len(replicas) == count:
            return
        manifest = self.manifest_of(service)
        if manifest is None:
            return
        runtime = self.runtimes[manifest.runtime.kind]
        for replica in dead:
            log.warning("replica %s of %s exited; replacing it", replica.replica_id, service)
            replicas.remove(replica)
            runtime.stop(replica)  # a container is removed (its log kept)
        while len(replicas) < count:
            replicas.append(runtime.start(manifest))
        while len(replicas) > count:
            runtime.stop(replicas.pop())

    def manifest_of(self, service: str) -> ServiceManifest | None:
        """The manifest of ``ns/name@1.2.3`` in the catalog, None if it is not loaded."""
        name, _, version = service.partition("@")
        raw = self.redis.hget(_keys.versions(name), version)
        return ServiceManifest.from_json(raw) if raw else None

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=5)
        with self._lock:
            everyone = [r for replicas in self.replicas.values() for r in replicas]
            for replica in everyone:  # signal all first, so they wind down together
                replica.terminate()
            for replica in everyone:
                kind = self.manifest_of(replica.service)
                runtime = self.runtimes.get(kind.runtime.kind if kind else RuntimeKind.PROCESS)
                if runtime is not None:
                    runtime.stop(replica)
            self.replicas.clear()
