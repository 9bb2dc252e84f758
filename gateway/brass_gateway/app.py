"""The gateway application: the data plane of Brass (DESIGN.md).

``create_app`` builds the FastAPI app; routes are thin and hand their work to ``calls`` and
``jobs``. Errors of the platform (``brass.BrassError``) become JSON bodies that the client
rebuilds as the same exception class; anything else becomes a 500 with an error id, the
traceback staying in the log.
"""

from __future__ import annotations

import asyncio
import logging
import secrets
import time
from collections.abc import AsyncIterator, MutableMapping
from contextlib import asynccontextmanager
from typing import Any

import redis as redis_sync
import redis.asyncio as redis_async
from fastapi import FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from brass import _keys
from brass._codec import Encoding, encode
from brass._direct import sweep_sockets
from brass._exceptions import BrassError, InternalError, NotFound
from brass._references import ServiceRef
from brass_registry.catalog import CachedCatalog
from brass_registry.datasets import open_dataset_store
from brass_registry.identity import Action, TokenStore, authorize

from . import calls, jobs
from .broker import LIVENESS_WINDOW_MS, Broker
from .metrics import GatewayMetrics
from .settings import GatewaySettings
from .state import GatewayState, make_payload_store

log = logging.getLogger("brass.gateway")
CALL_PATH = "/v1/services/{ns}/{name}/{version}/{method}"
STALE_WORKER_MS = 60_000
PAYLOAD_SWEEP_S = 60.0  # heartbeats older than this are forgotten
API_DESCRIPTION = """Brass serves robotics algorithms as versioned services.

Call a method with `POST /v1/services/{namespace}/{name}/{version}/{method}` and a body
`{"inputs": {...}, "data_mapping": {...}}`, in verbose JSON (`application/json`) or binary
msgpack (`application/x-brass-msgpack`). `version` is `1.2.3`, `1.2` (newest 1.2.x) or
`latest`. Add `?mode=job` to get a job id and poll `GET /v1/jobs/{id}`.
"""


def create_app(settings: GatewaySettings, extra_routers: tuple[Any, ...] = ()) -> FastAPI:
    holder: dict[str, GatewayState] = {}

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        state = await _start(settings)
        holder["state"] = state
        app.state.brass = state
        sweeper = asyncio.create_task(_sweep_payloads(state))
        if settings.transfer_socket:  # ready before the first push asks for it
            asyncio.get_running_loop().run_in_executor(None, state.transfer_server.start)
        warming = asyncio.create_task(_warm_up(app))
        try:
            yield
        finally:
            warming.cancel()
            sweeper.cancel()
            state.close()
            await state.broker.stop()
            await state.catalog.stop()
            await state.redis.aclose()

    app = FastAPI(title="Brass gateway", version="1", description=API_DESCRIPTION,
                  lifespan=lifespan)
    _install_error_handlers(app)
    _install_routes(app, lambda: holder["state"])
    for router in extra_routers:
        app.include_router(router)
    return app


async def _start(settings: GatewaySettings) -> GatewayState:
    redis = redis_async.Redis.from_url(settings.redis_url, max_connections=256)
    sync_redis = redis_sync.Redis.from_url(settings.redis_url)
    catalog = CachedCatalog(redis)
    await catalog.start()
    broker = Broker(redis, settings.gateway_id, settings.redis_url,
                    settings.reply_socket)
    await broker.start()
    state = GatewayState(settings=settings, redis=redis, catalog=catalog, broker=broker,
                         payloads=make_payload_store(settings, sync_redis),
                         tokens=TokenStore(redis),
                         datasets=open_dataset_store(settings.home / "datasets"),
                         metrics=GatewayMetrics(lambda: _queue_depths(broker)))
    return state


async def _warm_up(app: FastAPI) -> None:
    """Pay the first request's costs before a user does: FastAPI builds each included
    router's routes (their parameter models) on the first request that reaches it, and
    anyio imports its thread backend on the first ``run_in_threadpool``. Together about
    0.1 s, once. Each API route taking GET without path parameters is asked for, without
    a token (what it answers does not matter here; the docs are left to their first
    reader)."""
    await run_in_threadpool(lambda: None)
    # Included routers (datasets, the registry's) are not in app.routes: one path each.
    paths = sorted({"/v1/datasets", "/v1/namespaces/_/owners"} | {path for route in app.routes
                    if isinstance(path := getattr(route, "path", None), str)
                    and "GET" in getattr(route, "methods", ()) and "{" not in path
                    and path.startswith(("/v1/", "/healthz", "/readyz", "/metrics"))})

    async def receive() -> dict[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(_: MutableMapping[str, Any]) -> None:
        pass

    for path in paths:
        scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
                 "method": "GET", "scheme": "http", "path": path, "raw_path": path.encode(),
                 "query_string": b"", "root_path": "", "headers": [],
                 "client": ("127.0.0.1", 0), "server": ("127.0.0.1", 0)}
        try:
            await app(scope, receive, send)
        except Exception:  # a warm-up never stops the gateway
            log.debug("warm-up request to %s failed", path, exc_info=True)


async def _sweep_payloads(state: GatewayState) -> None:
    """Remove payload files that nobody collected (their caller gave up or a worker died
    holding them), and the reply sockets of gateways that are gone."""
    sweep = getattr(state.payloads, "sweep", None)
    directory = getattr(state.payloads, "directory", None)
    while sweep is not None:
        await asyncio.sleep(PAYLOAD_SWEEP_S)
        try:
            removed = await asyncio.to_thread(sweep)
            if removed:
                log.info("removed %d abandoned payload(s)", removed)
            if directory is not None:
                gone = await asyncio.to_thread(sweep_sockets, directory)
                if gone:
                    log.info("removed %d reply socket(s) of gateways that are gone", gone)
        except OSError:
            log.warning("sweeping payloads failed", exc_info=True)


def _queue_depths(broker: Broker) -> dict[str, tuple[int, int, int]]:
    services = set(broker.in_flight) | set(broker.queue_depth)
    return {s: (broker.in_flight.get(s, 0), *broker.queue_depth.get(s, (0, 0)))
            for s in services}


def error_response(exc: BrassError, request: Request) -> Response:
    answer = calls.reply_encoding(request, Encoding.VERBOSE)
    headers = {}
    if "retry_after" in exc.details:
        headers["retry-after"] = str(exc.details["retry_after"])
    return Response(encode({"error": exc.to_wire()}, answer), status_code=exc.status,
                    media_type=answer.value, headers=headers)


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(BrassError)
    async def brass_error(request: Request, exc: BrassError) -> Response:
        return error_response(exc, request)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        if exc.status_code == 404:
            return error_response(NotFound(f"no route {request.url.path}; see /docs"), request)
        return JSONResponse({"error": {"type": "BrassError", "status": exc.status_code,
                                       "message": str(exc.detail), "details": {}}},
                            status_code=exc.status_code)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> Response:
        from brass._exceptions import ValidationError

        first = exc.errors()[0] if exc.errors() else {}
        where = ".".join(str(p) for p in first.get("loc", ()))
        return error_response(ValidationError(f"{where}: {first.get('msg', 'invalid')}"),
                              request)

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception) -> Response:
        error_id = secrets.token_hex(6)
        log.error("unhandled error %s on %s", error_id, request.url.path, exc_info=exc,
                  extra={"error_id": error_id})
        return error_response(InternalError(f"internal error (error id {error_id}; details "
                                            "are in the gateway log)", error_id=error_id),
                              request)


def _install_routes(app: FastAPI, state: Any) -> None:
    @app.get("/healthz", tags=["operations"], summary="The process is up")
    async def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/readyz", tags=["operations"], summary="The broker answers")
    async def readyz() -> Response:
        try:
            await state().redis.ping()
        except Exception as exc:
            return JSONResponse({"status": "unavailable", "reason": str(exc)}, 503)
        return JSONResponse({"status": "ready"})

    @app.get("/metrics", tags=["operations"],
             summary="Prometheus metrics (an admin token: they name every service)")
    async def metrics(request: Request) -> Response:
        # The labels name private services too, so only operators read them.
        authorize(await state().identify(request.headers.get("authorization")), Action.ADMIN,
                  "metrics")
        return Response(generate_latest(state().metrics.registry),
                        media_type=CONTENT_TYPE_LATEST)

    @app.get("/v1/services", tags=["services"], summary="List services and their versions")
    async def list_services(request: Request) -> dict[str, Any]:
        s = state()
        who = authorize(await s.identify(request.headers.get("authorization")), Action.CALL,
                        "services")
        out = []
        for name in await s.catalog.visible_services(who):
            versions = sorted(await s.catalog.manifests(name))
            out.append({"service": name, "versions": [str(v) for v in versions]})
        return {"services": out}

    @app.get("/v1/services/{ns}/{name}", tags=["services"], summary="Versions of a service")
    async def service_versions(ns: str, name: str, request: Request) -> dict[str, Any]:
        s = state()
        ref = ServiceRef.parse(f"{ns}/{name}")
        who = authorize(await s.identify(request.headers.get("authorization")), Action.CALL,
                        ref.qualified_name)
        await s.catalog.resolve(ref, who)  # the 404 of unknown (or invisible) services
        manifests = await s.catalog.manifests(ref.qualified_name)
        return {"service": ref.qualified_name,
                "versions": [manifests[v].public_view() for v in sorted(manifests)]}

    @app.get("/v1/services/{ns}/{name}/{version}", tags=["services"],
             summary="The manifest (methods, types, data resources) of a version")
    async def service_manifest(ns: str, name: str, version: str,
                               request: Request) -> dict[str, Any]:
        s = state()
        ref = ServiceRef.parse(f"{ns}/{name}@{version}")
        who = authorize(await s.identify(request.headers.get("authorization")), Action.CALL,
                        ref.qualified_name)
        return (await s.catalog.resolve(ref, who)).public_view()

    @app.post(CALL_PATH, tags=["calls"],
              summary="Call a method",
              openapi_extra={"requestBody": {"content": {
                  "application/json": {"schema": {"type": "object", "properties": {
                      "inputs": {"type": "object"}, "data_mapping": {"type": "object"},
                      "timeout_s": {"type": "number"}}}},
                  "application/x-brass-msgpack": {"schema": {"type": "string",
                                                             "format": "binary"}}}}})
    async def call(ns: str, name: str, version: str, method: str, request: Request) -> Response:
        # Served by front.GatewayASGI before FastAPI sees it; declared here for the
        # OpenAPI schema, and for apps that mount this FastAPI app on its own.
        return await calls.handle_call(state(), request, ns, name, version, method)


    @app.get("/v1/jobs/{job_id}", tags=["jobs"], summary="State, progress and result of a job")
    async def get_job(job_id: str, request: Request) -> Response:
        return await jobs.get_job(state(), request, job_id)

    @app.post("/v1/jobs/{job_id}/cancel", tags=["jobs"], summary="Cancel a job")
    async def cancel_job(job_id: str, request: Request) -> Response:
        return await jobs.cancel_job(state(), request, job_id)

    @app.get("/v1/workers", tags=["operations"], summary="Live workers per service version")
    async def live_workers(request: Request) -> dict[str, Any]:
        s = state()
        who = authorize(await s.identify(request.headers.get("authorization")), Action.CALL,
                        "workers")
        out: dict[str, list[str]] = {}
        since = time.time() * 1000 - LIVENESS_WINDOW_MS
        async for key in s.redis.scan_iter(match=_keys.workers("*")):
            service = key.decode()[len(_keys.workers("")):]
            if not await s.catalog.visible(who, service.partition("@")[0]):
                continue
            await s.redis.zremrangebyscore(key, "-inf", since - STALE_WORKER_MS)
            live = await s.redis.zrangebyscore(key, since, "+inf")
            if live:
                out[service] = sorted(w.decode() for w in live)
        return {"workers": out}
