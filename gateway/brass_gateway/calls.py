"""``POST /v1/services/{ns}/{name}/{version}/{method}``: one call through the gateway.

Decode (400), authorize (401/403), resolve the version (404 listing what exists; a private
service the caller may not see is a 404 like an unknown one), validate
every input against its declared type (422 naming it), resolve the data mapping, hand the
request to the broker (503 without live workers, 504 past the deadline), and answer in the
encoding the client asked for.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import time
from collections.abc import AsyncIterator
from functools import lru_cache
from typing import Any

from fastapi import Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect

from brass import _keys
from brass._codec import Encoding, decode, decode_binary, encode, encode_binary
from brass._exceptions import BadRequest, Conflict, NotFound, PayloadTooLarge, ValidationError
from brass._manifest import MethodManifest, RuntimeKind, ServiceManifest
from brass._payloads import INLINE_LIMIT
from brass._peer import MAX_CALL_DEPTH
from brass._pipeline import PipelineSpec
from brass._references import DatasetRef, ServiceRef
from brass_registry.dataset_access import DatasetAccess, NamespaceOwners
from brass_registry.identity import Action, Identity, authorize

from .broker import Reply
from .http_protocol import BODY_SINK, MAPPED_BODY, BodySink
from .pipelines import PipelineRun
from .ros_bodies import RosCall
from .state import GatewayState, type_of

log = logging.getLogger("brass.gateway")
_CHOSEN_ID = re.compile(r"[A-Za-z0-9_-]{8,64}")
BODY_KEYS = {"inputs", "data_mapping", "timeout_s"}
_service_ref = lru_cache(maxsize=4096)(ServiceRef.parse)  # every call parses its route


def headers_of(request: Request) -> dict[str, str]:
    """The request's headers as a dict, built once per request (the first of a repeated
    name wins, as with Starlette's ``Headers.get``): a call reads about ten of them, and
    each lookup in Starlette's ``Headers`` scans the whole list."""
    scope = request.scope
    found = scope.get("brass.headers")
    if found is None:
        found = scope["brass.headers"] = {
            name.decode("latin-1"): value.decode("latin-1")
            for name, value in reversed(scope["headers"])}
    return found  # type: ignore[no-any-return]


def request_id(request: Request) -> tuple[str, bool]:
    """The call's id, and whether the client chose it (a retry may reuse it: the same id
    gets the same answer). 400 for an id that is not 8-64 letters, digits, '-' or '_' (a
    UUID is one): ignored, the client would believe its retries safe."""
    given = headers_of(request).get("x-request-id")
    if given is None:
        return _new_id(), False
    if is_request_id(given):
        return given, True
    raise BadRequest(f"X-Request-Id {given[:80]!r}: expected 8 to 64 letters, digits, '-' or "
                     "'_' (a UUID, say)", header="x-request-id")


def is_request_id(text: str) -> bool:
    """Whether ``text`` may be a call's (and so a job's) id."""
    return _CHOSEN_ID.fullmatch(text) is not None


class _RandomIds:
    """Random 96-bit ids in hex, 512 from each ``os.urandom`` (a syscall per call showed in
    the gateway's profile)."""

    def __init__(self, batch: int = 512) -> None:
        self._batch, self._hex, self._at = batch, "", 0

    def __call__(self) -> str:
        if self._at >= len(self._hex):
            self._hex, self._at = os.urandom(12 * self._batch).hex(), 0
        self._at += 24
        return self._hex[self._at - 24:self._at]


_new_id = _RandomIds()


def reply_encoding(request: Request, sent: Encoding) -> Encoding:
    accept = headers_of(request).get("accept", "")
    if "msgpack" in accept:
        return Encoding.BINARY
    if "json" in accept:
        return Encoding.VERBOSE
    return sent


async def _pieces(request: Request) -> AsyncIterator[bytes]:
    """The body's pieces straight from ``receive`` (what ``Request.stream`` does, without
    its bookkeeping)."""
    receive = request.receive
    while True:
        message = await receive()
        if message["type"] == "http.disconnect":
            raise ClientDisconnect()
        piece = message.get("body", b"")
        if piece:
            yield piece
        if not message.get("more_body", False):
            return


async def read_body(request: Request, limit: int) -> bytes:
    _declared_length(request, limit)
    chunks, size = [], 0
    async for chunk in _pieces(request):
        size += len(chunk)
        if size > limit:
            raise PayloadTooLarge(f"request body is over the limit of {limit} bytes")
        chunks.append(chunk)
    return chunks[0] if len(chunks) == 1 else b"".join(chunks)


def _declared_length(request: Request, limit: int) -> int | None:
    declared = headers_of(request).get("content-length")
    if declared is None or not declared.isdigit():
        return None
    if int(declared) > limit:
        raise PayloadTooLarge(f"request body of {int(declared)} bytes is over the limit of "
                              f"{limit} bytes")
    return int(declared)


async def read_body_to_payload(state: GatewayState, request: Request,
                               reuse: str | None = None) -> tuple[Any, str]:
    """A large binary body written to the payload store as it arrives (by the HTTP parser
    itself where the server offers a body sink; no joined copy in memory; over the kept file
    ``reuse`` if given), then mapped back for validation: the worker reads the very same
    file."""
    limit = state.settings.max_body_bytes
    writer = state.payloads.create(reuse)  # type: ignore[attr-defined]

    def write(piece: bytes) -> None:
        if writer.size + len(piece) > limit:
            raise PayloadTooLarge(f"request body is over the limit of {limit} bytes")
        writer.write_parts([piece])

    sink = BodySink(write)
    try:
        attach = request.scope.get("extensions", {}).get(BODY_SINK)
        if attach is not None:  # the parser writes the pieces (http_protocol)
            attach(sink)
        async for piece in _pieces(request):  # the pieces without a sink
            sink(piece)
        if sink.error is not None:
            raise sink.error
    except BaseException:
        writer.abort()
        raise
    ref = writer.finish()
    return state.payloads.get(ref), ref


def _streams_to_payload(state: GatewayState, request: Request, sent: Encoding) -> bool:
    if sent is not Encoding.BINARY or not hasattr(state.payloads, "create"):
        return False
    declared = _declared_length(request, state.settings.max_body_bytes)
    return declared is not None and declared > INLINE_LIMIT


def find_method(manifest: ServiceManifest, method: str) -> MethodManifest:
    found = manifest.method(method)
    if found is None:
        names = [m.name for m in manifest.methods]
        raise NotFound(f"{manifest.qualified_name}@{manifest.version} has no method "
                       f"{method!r}; methods: {names}", methods=names)
    return found


def check_inputs(method: MethodManifest, inputs: Any) -> None:
    """Every declared input present, nothing else, each of its declared type."""
    if not isinstance(inputs, dict):
        raise ValidationError(f"'inputs' must be an object of input name -> value, got "
                              f"{type(inputs).__name__}")
    names = [p.name for p in method.inputs]
    unknown = sorted(set(inputs) - set(names))
    if unknown:
        raise ValidationError(f"method {method.name!r}: unknown input(s) {unknown}; it takes "
                              f"{names}")
    for param in method.inputs:
        if param.name not in inputs:
            raise ValidationError(f"method {method.name!r}: missing input {param.name!r} "
                                  f"({param.type})")
        type_of(param.type).from_wire(inputs[param.name], f"input {param.name!r}")


def parse_body(body: bytes, encoding: Encoding) -> dict[str, Any]:
    if not body:
        return {"inputs": {}}
    tree = decode(body, encoding)
    if not isinstance(tree, dict):
        raise BadRequest(f"request body must be an object with keys {sorted(BODY_KEYS)}, got "
                         f"{type(tree).__name__}")
    unknown = sorted(set(tree) - BODY_KEYS)
    if unknown:
        raise BadRequest(f"request body has unknown key(s) {unknown}; expected "
                         f"{sorted(BODY_KEYS)}")
    return tree


async def resolve_mapping(state: GatewayState, manifest: ServiceManifest, mapping: Any,
                          identity: Identity) -> dict[str, dict[str, Any]]:
    """Each mapped resource as a pinned dataset version; 422 for resources the service does
    not declare, 404 for unknown datasets (and for private ones the caller may not read),
    403 for a writable mapping of a dataset the caller may read but not write."""
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict) or not all(isinstance(v, str) for v in mapping.values()):
        raise ValidationError("'data_mapping' must map resource names to dataset references "
                              "such as 'YCB/kitchen@3'")
    declared = {r.name: r for r in manifest.data_resources}
    unknown = sorted(set(mapping) - set(declared))
    if unknown:
        raise ValidationError(f"data_mapping names resource(s) {unknown} that "
                              f"{manifest.qualified_name} does not declare; it declares "
                              f"{sorted(declared)}")
    resolved = {}
    access = DatasetAccess(state.datasets, NamespaceOwners(state.redis)) if mapping else None
    for name, target in mapping.items():
        ref = DatasetRef.parse(target)
        writable = declared[name].writable
        assert access is not None
        await access.read(identity, str(ref))  # 404 for private datasets of others
        if writable:
            await access.write(identity, str(ref))
        version = state.datasets.resolve(ref)
        materializer = state.materializer
        if materializer is not None and not writable and not materializer.built(version):
            await run_in_threadpool(materializer.materialize, version)
        resolved[name] = {"dataset": version.qualified_name, "version": version.version,
                          "writable": writable}
    return resolved


async def handle_call(state: GatewayState, request: Request, ns: str, name: str,
                      version: str, method: str) -> Response:
    started = time.perf_counter()
    rid, chosen = _new_id(), False
    status = 500
    try:
        rid, chosen = request_id(request)
        response = await _call(state, request, rid, chosen, ns, name, version, method)
        status = response.status_code
        return response
    except Exception as exc:
        status = getattr(exc, "status", 500)
        raise
    finally:
        elapsed = time.perf_counter() - started
        # the version resolved (``_call``), or, failed before that, the URL's
        labels = (f"{ns}/{name}", request.scope.get("brass.version", version), method)
        state.metrics.observe(*labels, status, elapsed)
        state.access_log.write(request_id=rid, service=labels[0], version=labels[1],
                               method=method, status=status,
                               duration_ms=round(elapsed * 1000, 3))


async def _call(state: GatewayState, request: Request, rid: str, chosen_id: bool, ns: str,
                name: str, version: str, method: str) -> Response:
    headers = headers_of(request)
    identity = await state.identify(headers.get("authorization"))
    ref = _service_ref(f"{ns}/{name}@{version}")
    authorize(identity, Action.CALL, ref.qualified_name)
    assert identity is not None and state.limits is not None
    state.limits.take(identity.name, exempt=identity.is_admin)
    manifest = await state.catalog.resolve(ref, identity)  # private ones of others: 404
    request.scope["brass.version"] = manifest.version  # metrics and logs count under it
    spec = find_method(manifest, method)
    mode = request.query_params.get("mode", "sync") if request.scope["query_string"] else "sync"
    if mode not in ("sync", "job"):
        raise BadRequest(f"mode {mode!r}: expected 'sync' or 'job'")
    ros = RosCall.negotiate(headers, spec)  # ROS message bodies and replies
    sent = ros.sent or Encoding.from_content_type(headers.get("content-type"))
    answer = reply_encoding(request, sent)
    body_ref = None
    if not ros.body and _streams_to_payload(state, request, sent):
        body, body_ref = await read_body_to_payload(
            state, request, _kept(state, manifest, "request"))
    else:
        body = await read_body(request, state.settings.max_body_bytes)
    try:
        return await _forward(state, request, rid, chosen_id, manifest, spec, identity, mode,
                              ros, sent, answer, body, body_ref)
    except BaseException:
        if body_ref is not None:
            state.payloads.delete(body_ref)
        raise


def _kept(state: GatewayState, manifest: ServiceManifest, kind: str) -> str | None:
    """A kept payload file of this service version to write over, if the pool has one."""
    if state.pool is None:
        return None
    kept = state.pool.take(f"{manifest.qualified_name}@{manifest.version}", kind)
    return kept[0] if kept else None


async def _forward(state: GatewayState, request: Request, rid: str, chosen_id: bool,
                   manifest: ServiceManifest, spec: MethodManifest, identity: Identity,
                   mode: str, ros: RosCall, sent: Encoding, answer: Encoding, body: Any,
                   body_ref: str | None) -> Response:
    tree = ros.parse(body) if ros.body else parse_body(body, sent)
    inputs = ros.unwrap(tree.get("inputs", {}), spec)
    check_inputs(spec, inputs)
    mapping = await resolve_mapping(state, manifest, tree.get("data_mapping"), identity)
    timeout_s = _timeout(state, request, tree, identity)
    service = f"{manifest.qualified_name}@{manifest.version}"
    chain = call_chain(identity, service)
    if manifest.runtime.kind is RuntimeKind.PIPELINE:
        return await _run_pipeline(state, manifest, rid, identity, inputs, mapping, timeout_s,
                                   mode, answer)
    await state.broker.require_live_worker(service)
    state.limits.admit(service, state.broker.queue_depth.get(service, (0, 0))[0])  # type: ignore[union-attr]
    # A binary body is forwarded as it came: the worker decodes the same bytes in place.
    forward = body if sent is Encoding.BINARY and not ros.converted else encode_binary(
        {"inputs": inputs})
    if body_ref is not None and forward is not body:
        state.payloads.delete(body_ref)  # the inputs changed form: send the new encoding
        body_ref = None
    del tree, inputs, body  # views into a mapped body: let it go once forwarded
    now = time.time()
    deadline_ms = int((now + (timeout_s if mode != "job" else _keys.JOB_TTL_S)) * 1000)
    fields = {_keys.F_ID: rid, _keys.F_METHOD: spec.name,
              _keys.F_MAPPING: json.dumps(mapping) if mapping else "{}",
              _keys.F_IDENTITY: identity.name,
              _keys.F_DEADLINE: int((now + timeout_s) * 1000),
              _keys.F_CHAIN: _chain_json(tuple(chain)),
              _keys.F_CALL_AS: await state.call_credential(identity, deadline_ms, chain)}
    if chosen_id or mode == "job":
        fields[_keys.F_MAY_REPEAT] = "1"  # the worker checks it was not answered already
    if body_ref is None and len(forward) > INLINE_LIMIT:
        body_ref = state.payloads.put_parts([forward], _kept(state, manifest, "request"))
    if body_ref is not None:
        fields[_keys.F_BODY_REF] = body_ref
    else:
        fields[_keys.F_BODY] = forward
    del forward
    headers = {"x-request-id": rid, "x-brass-version": manifest.version,
               "x-brass-gateway": state.settings.gateway_id}
    if mode == "job":
        return await _submit_job(state, service, spec.name, rid, fields, identity, headers,
                                 answer)
    pool, offered = state.pool, None
    if pool is not None:  # this call's files are kept for the next calls to the service
        if body_ref is not None:
            fields[_keys.F_BODY_KEPT] = "1"
        offered = pool.take(service, "reply")
        if offered is not None:
            fields[_keys.F_REPLY_INTO] = offered[0]
    try:
        reply = await state.broker.call(service, rid, fields, timeout_s)
    except BaseException:
        if pool is not None and offered is not None:
            pool.withdraw(offered)
        raise  # the body's file is deleted by _call
    if pool is not None:
        if body_ref is not None:
            pool.give(service, "request", body_ref)
        if offered is not None:
            pool.take_back(service, "reply", offered)
    if ros.reply:
        return ros.respond(_reply_response(state, reply, Encoding.BINARY, headers), spec)
    return _reply_response(state, reply, answer, headers, service)


async def _run_pipeline(state: GatewayState, manifest: ServiceManifest, rid: str,
                        identity: Identity, inputs: dict[str, Any],
                        mapping: dict[str, dict[str, Any]], timeout_s: float, mode: str,
                        answer: Encoding) -> Response:
    if mode == "job":
        raise BadRequest(f"{manifest.qualified_name} is a pipeline: call it synchronously")
    spec = PipelineSpec.model_validate(manifest.runtime.pipeline)
    run = PipelineRun(state, spec, rid, identity, inputs, time.time() + timeout_s, mapping)
    tree = await run.run()
    headers = {"x-request-id": rid, "x-brass-version": manifest.version,
               "x-brass-gateway": state.settings.gateway_id}
    return Response(encode(tree, answer), media_type=answer.value, headers=headers)


@lru_cache(maxsize=4096)
def _chain_json(chain: tuple[str, ...]) -> str:
    return json.dumps(list(chain))


def call_chain(identity: Identity, service: str) -> list[str]:
    """The services a call comes through, ending with ``service``; a service's own call
    (``self.call``) back into a service on its chain, or past ``MAX_CALL_DEPTH``, is a 400."""
    chain = [*identity.chain, service]
    if service in identity.chain:
        raise BadRequest(f"call cycle refused: {' -> '.join(chain)}")
    if len(chain) > MAX_CALL_DEPTH:
        raise BadRequest(f"call chain deeper than {MAX_CALL_DEPTH}: {' -> '.join(chain)}")
    return chain


def _timeout(state: GatewayState, request: Request, tree: dict[str, Any],
             identity: Identity) -> float:
    raw = headers_of(request).get("x-brass-timeout") or tree.get("timeout_s")
    value = state.settings.default_timeout_s
    if raw is not None:
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise BadRequest(f"timeout {raw!r}: expected seconds as a number") from None
        if not value > 0:
            raise BadRequest(f"timeout {value:g} s: expected a positive number of seconds")
    if identity.deadline_ms:  # a service's own call ends with the call that made it
        value = min(value, max(identity.deadline_ms / 1000 - time.time(), 0.001))
    return min(value, state.settings.max_timeout_s)  # the operator's cap wins


def _reply_response(state: GatewayState, reply: Reply, answer: Encoding,
                    headers: dict[str, str], service: str = "") -> Response:
    """The HTTP response for ``reply``. A reply in a payload file is sent from the file's
    mapping. With ``service``, a binary reply goes out as it came (``_FileReply``), and its
    file is kept for that service's next reply."""
    body: Any = reply.body
    if reply.body_ref:
        mapped = state.payloads.get(reply.body_ref)
        if reply.status >= 400:
            headers.update(_error_headers(decode_binary(memoryview(mapped))))
        if service and answer is Encoding.BINARY and not isinstance(mapped, bytes):
            keep = state.pool is not None and reply.status < 400
            return _FileReply(mapped, state, service if keep else "",
                              reply.body_ref, status_code=reply.status,
                              media_type=answer.value, headers=headers)
        # Unlinked now: its pages live on until the response has been written.
        body = memoryview(mapped) if not isinstance(mapped, bytes) else mapped
        state.payloads.delete(reply.body_ref)
    elif reply.status >= 400:
        headers.update(_error_headers(decode_binary(body)))
    if answer is Encoding.VERBOSE:
        body = encode(decode_binary(body), Encoding.VERBOSE)
    return Response(body, status_code=reply.status, media_type=answer.value, headers=headers)


class _FileReply(Response):
    """A reply sent from the mapping of its payload file, as a ``MappedBody`` where the
    server takes one (``http_protocol.MAPPED_BODY``). Written, the file goes to the pool for
    ``service``'s next reply, or is deleted without ``service``. It is deleted too while
    the server still holds part of the mapping, unsent (a slow client; the mapping cannot be
    closed then): the pool's next writer would write over pages still to be sent."""

    def __init__(self, mapped: Any, state: GatewayState, service: str, ref: str,
                 **kwargs: Any) -> None:
        super().__init__(memoryview(mapped), **kwargs)
        self._mapped, self._state, self._service, self._ref = mapped, state, service, ref

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        view: memoryview = self.body  # type: ignore[assignment]
        mapped_body = scope.get("extensions", {}).get(MAPPED_BODY)
        if mapped_body is not None:
            self.body = mapped_body(view)
        try:
            await super().__call__(scope, receive, send)
        finally:
            rest = getattr(self.body, "rest", None)
            self.body = b""
            with contextlib.suppress(BufferError):
                if rest is not None:
                    rest.release()
                view.release()
            try:
                self._mapped.close()
            except BufferError:  # the server holds a view of it still
                self._state.payloads.delete(self._ref)
            else:
                if self._service:
                    assert self._state.pool is not None
                    self._state.pool.give(self._service, "reply", self._ref)
                else:
                    self._state.payloads.delete(self._ref)


def _error_headers(tree: Any) -> dict[str, str]:
    details = tree.get("error", {}).get("details", {}) if isinstance(tree, dict) else {}
    retry = details.get("retry_after")
    return {"retry-after": str(retry)} if retry is not None else {}


# KEYS: the job hash; ARGV: owner, service, method, created, ttl
_NEW_JOB = """
if redis.call('HSETNX', KEYS[1], 'owner', ARGV[1]) == 1 then
  redis.call('HSET', KEYS[1], 'state', 'queued', 'service', ARGV[2], 'method', ARGV[3],
             'progress', '0', 'message', '', 'created', ARGV[4])
  redis.call('EXPIRE', KEYS[1], ARGV[5])
  return {1, ARGV[1], 'queued'}
end
return {0, redis.call('HGET', KEYS[1], 'owner'), redis.call('HGET', KEYS[1], 'state') or ''}
"""


async def _submit_job(state: GatewayState, service: str, method: str, rid: str,
                      fields: dict[str, Any], identity: Identity, headers: dict[str, str],
                      answer: Encoding) -> Response:
    # the first submission with an id creates the job and owns it; a repeat (a retry with
    # the client's id) is told where the job is, without queueing it again; another
    # caller's is a 409
    created, owner, job_state = await state.redis.eval(
        _NEW_JOB, 1, _keys.job(rid), identity.name, service, method, f"{time.time():.3f}",
        _keys.JOB_TTL_S)
    if not created:
        if owner.decode() != identity.name:
            raise Conflict(f"job id {rid} is taken: submit the job with another "
                           "X-Request-Id", request_id=rid)
        tree = {"job_id": rid, "state": job_state.decode(), "url": f"/v1/jobs/{rid}"}
        return Response(encode(tree, answer), status_code=202, media_type=answer.value,
                        headers=headers)
    await state.broker.enqueue(service, {**fields, _keys.F_JOB: "1",
                                         _keys.F_DEADLINE: 0})
    tree = {"job_id": rid, "state": "queued", "url": f"/v1/jobs/{rid}"}
    return Response(encode(tree, answer), status_code=202, media_type=answer.value,
                    headers=headers)
