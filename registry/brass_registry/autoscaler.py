"""The autoscaler: a registry loop that sets the desired replicas of each service version
with a ``ScalingPolicy`` from its queue, between ``min_replicas`` and ``max_replicas``; the
``ReplicaController`` then starts or stops replicas, whatever their runtime.

Signals, read from Redis every tick (answered entries are deleted, so a stream's length is
what waits or runs; the group's pending count is what runs):

- **queue depth** ``XLEN brass:stream:<ns/name@v>``: the replicas wanted are
  ``ceil(depth / target_queue)``;
- **queue wait**, the age of the oldest request no worker has taken yet: above
  ``target_wait_s``, one more replica (once every replica wanted is live, so a replica
  still starting is not counted twice).

Scaling up is immediate; scaling down waits until the demand has stayed lower for
``idle_s``. A policy with ``min_replicas=0`` lets an idle version stop every replica: the
gateway then sends the first call to the stream anyway and publishes a wake-up
(``WAKE_CHANNEL``), the loop starts a replica at once, and the time from that wake-up to
the replica's first heartbeat is recorded as the version's cold start (``GET
/v1/autoscale``).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, ConfigDict, Field, model_validator

from brass import _keys
from brass._exceptions import BadRequest, NotFound
from brass._manifest import RuntimeKind, ServiceManifest
from brass._references import ServiceRef

from .controller import ReplicaController
from .dataset_access import NamespaceOwners
from .identity import Action, authorize

log = logging.getLogger("brass.autoscaler")
POLICIES = _keys.PREFIX + "autoscale:policies"      # hash "ns/name@v" -> ScalingPolicy JSON
COLD_STARTS = _keys.PREFIX + "autoscale:cold_start"  # hash "ns/name@v" -> seconds, last one
WAKE_CHANNEL = _keys.PREFIX + "autoscale:wake"      # pub/sub: "ns/name@v" has a call waiting
LIVENESS_WINDOW_MS = 3000


class ScalingPolicy(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    min_replicas: int = Field(1, ge=0, le=64)
    max_replicas: int = Field(1, ge=1, le=64)
    target_queue: float = Field(2.0, gt=0, description="calls waiting or running per replica")
    target_wait_s: float = Field(1.0, gt=0, description="oldest untaken call's age")
    idle_s: float = Field(30.0, ge=0, description="lower demand this long scales down")

    @model_validator(mode="after")
    def _ordered(self) -> ScalingPolicy:
        if self.min_replicas > self.max_replicas:
            raise ValueError(f"min_replicas {self.min_replicas} is above max_replicas "
                             f"{self.max_replicas}")
        return self

    def clamp(self, count: int) -> int:
        return max(self.min_replicas, min(self.max_replicas, count))


@dataclass(frozen=True)
class QueueLoad:
    depth: int          # waiting + running
    waiting: int        # not taken by any worker yet
    oldest_wait_s: float
    live: int           # workers with a recent heartbeat


@dataclass
class ScalingState:
    """What the loop remembers of one version between ticks."""

    low_since: float | None = None
    cold_since: float | None = None


def decide(policy: ScalingPolicy, current: int, load: QueueLoad, state: ScalingState,
           now: float) -> int:
    """The replicas ``service`` should have now (pure, so tests can drive it)."""
    wanted = math.ceil(load.depth / policy.target_queue)
    if load.waiting and load.oldest_wait_s > policy.target_wait_s and load.live >= current:
        wanted = max(wanted, current + 1)
    wanted = policy.clamp(wanted)
    if wanted >= current:
        state.low_since = None
        return wanted
    if state.low_since is None:
        state.low_since = now
    if now - state.low_since >= policy.idle_s:
        state.low_since = None
        return wanted
    return current


def measure(redis: Any, service: str) -> QueueLoad:
    """Queue depth, untaken calls and their wait, and live workers of ``service``."""
    stream = _keys.stream(service)
    pipe = redis.pipeline(transaction=False)
    pipe.xlen(stream)
    pipe.xinfo_groups(stream)
    pipe.zcount(_keys.workers(service), time.time() * 1000 - LIVENESS_WINDOW_MS, "+inf")
    depth, groups, live = pipe.execute(raise_on_error=False)
    if isinstance(depth, Exception) or isinstance(groups, Exception):
        return QueueLoad(0, 0, 0.0, 0 if isinstance(live, Exception) else int(live))
    group = next((g for g in groups if g["name"] in (_keys.GROUP, _keys.GROUP.encode())), None)
    pending = int(group["pending"]) if group else 0
    waiting = max(int(depth) - pending, 0)
    oldest = 0.0
    if waiting:
        start = "-" if group is None else b"(" + _as_bytes(group["last-delivered-id"])
        first = redis.xrange(stream, min=start, count=1)
        if first:
            oldest = max(time.time() - int(first[0][0].split(b"-")[0]) / 1000, 0.0)
    return QueueLoad(int(depth), waiting, oldest, int(live))


def _as_bytes(value: Any) -> bytes:
    return value if isinstance(value, bytes) else str(value).encode()


def policies(redis: Any) -> dict[str, ScalingPolicy]:
    return {k.decode(): ScalingPolicy.model_validate_json(v)
            for k, v in redis.hgetall(POLICIES).items()}


@dataclass
class Autoscaler:
    """The loop: a thread beside the replica controller in the registry's process."""

    redis: Any  # a sync redis.Redis
    controller: ReplicaController
    interval_s: float = 0.5
    states: dict[str, ScalingState] = field(default_factory=dict)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="autoscaler", daemon=True)
        self._thread.start()

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=5)

    def _loop(self) -> None:
        pubsub = self.redis.pubsub(ignore_subscribe_messages=True)
        pubsub.subscribe(WAKE_CHANNEL)
        try:
            while not self._stop.is_set():
                try:
                    # A wake-up (a call for a version at zero) ends the wait at once.
                    pubsub.get_message(timeout=self.interval_s)
                    self.tick()
                except Exception:
                    log.exception("autoscaler tick failed; retrying")
                    self._stop.wait(self.interval_s)
        finally:
            pubsub.close()

    def tick(self, now: float | None = None) -> dict[str, int]:
        """One pass over every version with a policy; the new desired counts."""
        now = time.monotonic() if now is None else now
        desired = self.controller.desired()
        changed = {}
        for service, policy in policies(self.redis).items():
            state = self.states.setdefault(service, ScalingState())
            load = measure(self.redis, service)
            current = desired.get(service, 0)
            self._note_cold_start(service, state, current, load, now)
            target = decide(policy, current, load, state, now)
            if target != current:
                manifest = self.controller.manifest_of(service)
                if manifest is None:
                    continue
                log.info("scaling %s from %d to %d replica(s) (queue %d, waiting %d, "
                         "oldest %.1f s)", service, current, target, load.depth, load.waiting,
                         load.oldest_wait_s)
                if current == 0:
                    state.cold_since = now
                self.controller.set_desired(manifest, target)
                changed[service] = target
        return changed

    def _note_cold_start(self, service: str, state: ScalingState, current: int,
                         load: QueueLoad, now: float) -> None:
        if state.cold_since is not None and load.live > 0:
            seconds = now - state.cold_since
            log.info("cold start of %s: first replica live after %.2f s", service, seconds)
            self.redis.hset(COLD_STARTS, service, f"{seconds:.3f}")
            state.cold_since = None


def set_policy(redis: Any, manifest: ServiceManifest, policy: ScalingPolicy) -> None:
    """Store ``policy`` for ``manifest``'s version (sync redis; see the router for async)."""
    redis.hset(POLICIES, f"{manifest.qualified_name}@{manifest.version}", policy.model_dump_json())


def autoscale_router(controller: ReplicaController | None) -> APIRouter:
    """``PUT /v1/services/{ns}/{name}/{version}/autoscale`` and ``GET /v1/autoscale``."""
    router = APIRouter(tags=["registry"])

    def gateway(request: Request) -> Any:
        return request.app.state.brass

    async def owned(request: Request, ref: ServiceRef) -> ServiceManifest:
        """The manifest ``ref`` selects, for one of its namespace's owners (or an admin):
        others get 403, or the unknown-service 404 for a private service they cannot see."""
        state = gateway(request)
        who = authorize(await state.identify(request.headers.get("authorization")),
                        Action.LOAD, ref.qualified_name)
        manifest: ServiceManifest = await state.catalog.resolve(ref, who)
        if not who.is_admin:
            owners = await NamespaceOwners(state.redis).get(ref.namespace)
            authorize(who, Action.LOAD, ref.qualified_name,
                      lambda checked, _ns: checked.name in owners)
        return manifest

    @router.put("/v1/services/{ns}/{name}/{version}/autoscale",
                summary="Scale a version between min and max replicas by its queue")
    async def put_policy(ns: str, name: str, version: str, policy: ScalingPolicy,
                         request: Request) -> dict[str, Any]:
        state = gateway(request)
        manifest = await owned(request, ServiceRef.parse(f"{ns}/{name}@{version}"))
        if manifest.runtime.kind is RuntimeKind.PIPELINE:
            raise BadRequest(f"{manifest.qualified_name} is a pipeline: it has no replicas")
        service = f"{manifest.qualified_name}@{manifest.version}"
        await state.redis.hset(POLICIES, service, policy.model_dump_json())
        current = int(await state.redis.hget(_keys.DESIRED_REPLICAS, service) or 0)
        if policy.clamp(current) != current:
            if controller is not None:
                controller.set_desired(manifest, policy.clamp(current))
            else:
                await state.redis.hset(_keys.DESIRED_REPLICAS, service, policy.clamp(current))
        return {"service": service, "policy": policy.model_dump()}

    @router.get("/v1/autoscale", summary="Scaling policies and last cold starts")
    async def get_policies(request: Request) -> dict[str, Any]:
        state = gateway(request)
        who = authorize(await state.identify(request.headers.get("authorization")),
                        Action.CALL, "autoscale")
        raw = await state.redis.hgetall(POLICIES)
        cold = await state.redis.hgetall(COLD_STARTS)
        seen = set(await state.catalog.visible_services(who))

        def shown(service: bytes) -> bool:   # ns/name@version, of a service it may see
            return service.decode().partition("@")[0] in seen
        return {"policies": {k.decode(): ScalingPolicy.model_validate_json(v).model_dump()
                             for k, v in raw.items() if shown(k)},
                "cold_start_s": {k.decode(): float(v) for k, v in cold.items() if shown(k)}}

    @router.delete("/v1/services/{ns}/{name}/{version}/autoscale",
                   summary="Stop autoscaling a version (its replicas stay as they are)")
    async def delete_policy(ns: str, name: str, version: str,
                            request: Request) -> dict[str, Any]:
        state = gateway(request)
        manifest = await owned(request, ServiceRef.parse(f"{ns}/{name}@{version}"))
        service = f"{manifest.qualified_name}@{manifest.version}"
        if not await state.redis.hdel(POLICIES, service):
            raise NotFound(f"{service} has no scaling policy")
        return {"service": service}

    return router


async def scales_from_zero(redis: Any, service: str) -> bool:
    """Whether ``service`` may sit at zero replicas and start one for a call (async)."""
    raw = await redis.hget(POLICIES, service)
    if not raw:
        return False
    policy = ScalingPolicy.model_validate_json(raw)
    return policy.min_replicas == 0 and policy.max_replicas >= 1
