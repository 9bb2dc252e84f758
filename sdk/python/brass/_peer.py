"""Service-to-service calls from inside a method (``self.call('ns/name', 'method', ...)``).

The call goes through the broker like any other: resolved against the catalog in Redis,
validated against the callee's declared types, appended to the callee's stream, and
answered on the calling worker's own reply stream. It carries the end-user's identity (not
the implementer's) and the caller's deadline, and the chain of services it came through:
a call back into a service already on the chain is refused, as is a chain deeper than
``MAX_CALL_DEPTH``. Workers given a gateway URL (every local worker of ``brass up``, whose
Redis user reaches only its own keys) call through the gateway instead, which applies the
same rules (``GatewayPeerCaller``).
"""

from __future__ import annotations

import json
import secrets
import time
from dataclasses import dataclass
from typing import Any

from . import _keys
from ._codec import decode_binary, encode_binary
from ._exceptions import (
    BadRequest,
    DeadlineExceeded,
    NotFound,
    ServiceUnavailable,
    ValidationError,
    error_from_wire,
)
from ._manifest import ServiceManifest
from ._payloads import INLINE_LIMIT, PayloadStore
from ._references import ServiceRef, Version
from ._types import parse_type_name

MAX_CALL_DEPTH = 8
LIVENESS_WINDOW_MS = 3000


@dataclass(frozen=True)
class CallOrigin:
    """Who a call is made for, until when, and through which services; ``credential`` is
    what the gateway signed for them (``GatewayPeerCaller`` sends it as the token)."""

    identity: str
    deadline_ms: int
    chain: tuple[str, ...]
    credential: str = ""


class GatewayPeerCaller:
    """The call through a gateway, as an end-user's call: the gateway checks the
    credential, the caller's right to see the service, the chain and the deadline. This is
    how workers whose Redis user reaches only their own keys call other services."""

    def __init__(self, gateway_url: str, transport: Any = None) -> None:
        """``gateway_url`` is http(s)://host:port, or ``unix:///path`` for the gateway's
        unix socket (Docker replicas, which have no network)."""
        import httpx

        if gateway_url.startswith("unix://"):
            transport = transport or httpx.HTTPTransport(uds=gateway_url[len("unix://"):],
                                                         retries=1)
            gateway_url = "http://brass-gateway"
        self.gateway_url = gateway_url
        self.transport = transport or httpx.HTTPTransport(retries=1)

    def call(self, origin: CallOrigin, service: str, method: str, args: tuple[Any, ...],
             kwargs: dict[str, Any], timeout_s: float | None = None) -> Any:
        from ._client import Client, ServiceProxy

        if not origin.credential:
            raise BadRequest("self.call: this request carries no call credential (it did "
                             "not come through a gateway)")
        left_s = (origin.deadline_ms / 1000 - time.time()) if origin.deadline_ms else 60.0
        if timeout_s is not None:
            left_s = min(left_s, timeout_s)
        if left_s <= 0:
            raise DeadlineExceeded(f"self.call: no time left to call {service}")
        client = Client(self.gateway_url, token=origin.credential, timeout_s=left_s,
                        transport=self.transport)
        proxy = ServiceProxy(client, ServiceRef.parse(service), None)
        target = getattr(proxy, method, None)
        if target is None or not hasattr(target, "spec"):
            raise NotFound(f"self.call: {service} has no method {method!r}; methods: "
                           f"{[m.name for m in proxy.manifest.methods]}")
        return target.call(*args, timeout_s=left_s, **kwargs).values()


class PeerCaller:
    def __init__(self, redis: Any, worker_id: str, payloads: PayloadStore) -> None:
        self.redis = redis
        self.reply_stream = _keys.replies(f"peer-{worker_id}")
        self.payloads = payloads
        # Our own stream, read from the start: a reply that lands before we start waiting
        # must not be missed (reading from "$" would).
        self.redis.delete(self.reply_stream)
        self.last_id = "0-0"

    def resolve(self, ref: ServiceRef, identity: str | None = None) -> ServiceManifest:
        """The manifest ``ref`` selects; a service private to a namespace ``identity`` does
        not own is as unknown as one never loaded."""
        raw = self.redis.hgetall(_keys.versions(ref.qualified_name))
        manifests = {Version.parse(v.decode()): m for v, m in raw.items()}
        version = ref.resolve(list(manifests))
        if version is None or (identity is not None and not self._visible(ref, identity)):
            raise NotFound(f"self.call: no service matches {ref}")
        return ServiceManifest.from_json(manifests[version])

    def _visible(self, ref: ServiceRef, identity: str) -> bool:
        if not self.redis.sismember(_keys.PRIVATE_SERVICES, ref.qualified_name):
            return True
        return bool(self.redis.sismember(_keys.owners(ref.namespace), identity))

    def call(self, origin: CallOrigin, service: str, method: str, args: tuple[Any, ...],
             kwargs: dict[str, Any], timeout_s: float | None = None) -> Any:
        manifest = self.resolve(ServiceRef.parse(service), origin.identity)
        target = f"{manifest.qualified_name}@{manifest.version}"
        self._check_chain(origin, target)
        spec = manifest.method(method)
        if spec is None:
            raise NotFound(f"self.call: {target} has no method {method!r}; methods: "
                           f"{[m.name for m in manifest.methods]}")
        inputs = _wire_inputs(spec, args, kwargs)
        deadline_ms = origin.deadline_ms or int((time.time() + 60) * 1000)
        if timeout_s is not None:
            deadline_ms = min(deadline_ms, int((time.time() + timeout_s) * 1000))
        self._require_worker(target)
        rid = secrets.token_hex(12)
        body = encode_binary({"inputs": inputs})
        fields: dict[str, Any] = {
            _keys.F_ID: rid, _keys.F_METHOD: method, _keys.F_MAPPING: "{}",
            _keys.F_IDENTITY: origin.identity, _keys.F_DEADLINE: deadline_ms,
            _keys.F_CHAIN: json.dumps([*origin.chain, target]),
            _keys.F_REPLY_TO: self.reply_stream}
        if len(body) > INLINE_LIMIT:
            fields[_keys.F_BODY_REF] = self.payloads.put(body)
        else:
            fields[_keys.F_BODY] = body
        self.redis.xadd(_keys.stream(target), fields)
        status, tree = self._wait(rid, deadline_ms, target)
        if status != 200 or "error" in tree:
            raise error_from_wire(tree, status)
        outputs = tree.get("outputs", {})
        values = [parse_type_name(p.type).from_wire(outputs.get(p.name), f"output {p.name!r}")
                  for p in spec.outputs]
        return None if not values else values[0] if len(values) == 1 else tuple(values)

    @staticmethod
    def _check_chain(origin: CallOrigin, target: str) -> None:
        chain = [*origin.chain, target]
        if target in origin.chain:
            raise BadRequest(f"call cycle refused: {' -> '.join(chain)}")
        if len(chain) > MAX_CALL_DEPTH:
            raise BadRequest(f"call chain deeper than {MAX_CALL_DEPTH}: {' -> '.join(chain)}")

    def _require_worker(self, target: str) -> None:
        since = time.time() * 1000 - LIVENESS_WINDOW_MS
        if not self.redis.zcount(_keys.workers(target), since, "+inf"):
            raise ServiceUnavailable(f"self.call: {target} has no live worker", retry_after=1)

    def _wait(self, rid: str, deadline_ms: int, target: str) -> tuple[int, dict[str, Any]]:
        while True:
            left_ms = deadline_ms - int(time.time() * 1000)
            if left_ms <= 0:
                raise DeadlineExceeded(f"self.call: {target} did not answer before the "
                                       "deadline")
            reply = self.redis.xread({self.reply_stream: self.last_id}, count=100,
                                     block=min(left_ms, 1000))
            for _, entries in reply or []:
                for entry_id, fields in entries:
                    self.last_id = entry_id
                    if fields[b"id"].decode() == rid:
                        return int(fields[b"status"]), self._tree(fields)

    def _tree(self, fields: dict[bytes, bytes]) -> dict[str, Any]:
        ref = (fields.get(b"body_ref") or b"").decode()
        if ref:
            tree = decode_binary(bytes(self.payloads.get(ref)))
            self.payloads.delete(ref)
            return dict(tree)
        return dict(decode_binary(fields[b"body"]))


def _wire_inputs(spec: Any, args: tuple[Any, ...], kwargs: dict[str, Any]) -> dict[str, Any]:
    names = [p.name for p in spec.inputs]
    if len(args) > len(names):
        raise ValidationError(f"self.call {spec.name}(): takes {len(names)} input(s), got "
                              f"{len(args)}")
    values = {**dict(zip(names, args)), **kwargs}
    unknown = sorted(set(values) - set(names))
    missing = [n for n in names if n not in values]
    if unknown or missing:
        raise ValidationError(f"self.call {spec.name}(): unknown input(s) {unknown}, missing "
                              f"input(s) {missing}")
    out = {}
    for param in spec.inputs:
        kind = parse_type_name(param.type)
        out[param.name] = kind.to_wire(kind.validate(values[param.name],
                                                     f"input {param.name!r}"))
    return out
