"""The service catalog against a real Redis: immutable versions and resolution."""

from __future__ import annotations

import asyncio

import pytest
import redis.asyncio as redis_async

import brass
from brass import Conflict, NotFound, ServiceRef
from brass._manifest import Runtime, ServiceManifest
from brass_registry.catalog import CachedCatalog, ServiceCatalog
from brass_registry.identity import Action, Identity, TokenStore, authorize, token_digest


def manifest(version: str, method: str = "run") -> ServiceManifest:
    return ServiceManifest(namespace="lab", name="svc", version=version,
                           methods=[{"name": method}], runtime=Runtime(entry="m:C"))


def run(coro):
    return asyncio.run(coro)


def test_versions_are_immutable_and_resolve_by_selector(redis_server):
    async def scenario():
        client = redis_async.Redis(unix_socket_path=redis_server.socket_file)
        catalog = ServiceCatalog(client)
        for version in ("1.0.0", "1.2.0", "1.10.1", "2.0.0"):
            assert await catalog.load(manifest(version))
        assert not await catalog.load(manifest("1.0.0"))
        with pytest.raises(Conflict):
            await catalog.load(manifest("1.0.0", method="other"))
        resolved = {sel: (await catalog.resolve(ServiceRef.parse(f"lab/svc@{sel}"))).version
                    for sel in ("latest", "1", "1.2", "1.10", "2.0.0")}
        with pytest.raises(NotFound, match="versions: \\['1.0.0', '1.2.0', '1.10.1'"):
            await catalog.resolve(ServiceRef.parse("lab/svc@3"))
        with pytest.raises(NotFound, match="unknown service lab/nope; services: \\['lab/svc'"):
            await catalog.resolve(ServiceRef.parse("lab/nope"))
        await client.aclose()
        return resolved

    assert run(scenario()) == {"latest": "2.0.0", "1": "1.10.1", "1.2": "1.2.0",
                               "1.10": "1.10.1", "2.0.0": "2.0.0"}


def test_cached_catalog_sees_new_versions_at_once(redis_server):
    async def scenario():
        client = redis_async.Redis(unix_socket_path=redis_server.socket_file)
        cached = CachedCatalog(client)
        await cached.start()
        await ServiceCatalog(client).load(manifest("1.0.0"))
        first = (await cached.resolve(ServiceRef.parse("lab/svc@1"))).version
        await ServiceCatalog(client).load(manifest("1.1.0"))
        for _ in range(100):  # the event arrives asynchronously; bounded wait
            if (await cached.resolve(ServiceRef.parse("lab/svc@1"))).version == "1.1.0":
                break
            await asyncio.sleep(0.02)
        second = (await cached.resolve(ServiceRef.parse("lab/svc@1"))).version
        pinned = (await cached.resolve(ServiceRef.parse("lab/svc@1.0.0"))).version
        await cached.stop()
        await client.aclose()
        return first, second, pinned

    assert run(scenario()) == ("1.0.0", "1.1.0", "1.0.0")


def test_tokens_are_stored_as_digests(redis_server):
    tokens = TokenStore(redis_server)
    token = tokens.create_sync("robot-7", {Action.CALL.value})
    stored = redis_server.hgetall("brass:tokens")
    assert token.encode() not in b"".join([*stored.keys(), *stored.values()])
    assert token_digest(token).encode() in stored
    assert len(token) >= 43  # 256 bits in url-safe base64


def test_authorize():
    caller = Identity("robot", frozenset({"call"}))
    assert authorize(caller, Action.CALL, "lab/svc") is caller
    with pytest.raises(brass.Forbidden, match="robot may not load lab/svc"):
        authorize(caller, Action.LOAD, "lab/svc")
    with pytest.raises(brass.Unauthorized):
        authorize(None, Action.CALL, "lab/svc")
    assert authorize(Identity("root", frozenset({"admin"})), Action.LOAD, "x").is_admin
