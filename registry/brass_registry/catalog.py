"""The service catalog: manifests of every loaded service version, kept in Redis.

Versions are immutable: loading a version again with the same manifest is a no-op, with a
different one a 409. Loading publishes an event so gateways drop their cached view at once,
which is what makes a new version callable immediately.

A service may be private to the owners of its namespace. To anyone else it does not exist:
every lookup made for an identity (``CachedCatalog.resolve(ref, identity)``, the listings)
answers exactly as for a name that was never loaded, down to the list of services in the 404.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from brass import _keys
from brass._exceptions import Conflict, NotFound
from brass._manifest import ServiceManifest
from brass._references import LATEST, ServiceRef, Version

from .identity import Identity

log = logging.getLogger("brass.registry")


class ServiceCatalog:
    """Reads and writes manifests (``redis`` is a ``redis.asyncio.Redis``)."""

    def __init__(self, redis: Any) -> None:
        self.redis = redis

    async def load(self, manifest: ServiceManifest) -> bool:
        """Register ``manifest``; True if it is new, False if it was already loaded."""
        key = _keys.versions(manifest.qualified_name)
        text = manifest.to_json()
        created = await self.redis.hsetnx(key, manifest.version, text)
        if not created:
            existing = ServiceManifest.from_json(await self.redis.hget(key, manifest.version))
            if existing != manifest:
                raise Conflict(f"{manifest.qualified_name}@{manifest.version} is already loaded"
                               " with a different manifest; versions are immutable, load it "
                               "as a new version")
            return False
        await self.redis.sadd(_keys.SERVICES, manifest.qualified_name)
        await self.redis.publish(_keys.REGISTRY_EVENTS, f"{manifest.qualified_name}@"
                                 f"{manifest.version}")
        return True

    async def services(self) -> list[str]:
        return sorted(m.decode() for m in await self.redis.smembers(_keys.SERVICES))

    async def private(self) -> frozenset[str]:
        return frozenset(m.decode() for m in await self.redis.smembers(_keys.PRIVATE_SERVICES))

    async def set_private(self, qualified_name: str, private: bool) -> None:
        """Hide ``qualified_name`` (every version, present and future) from all but the
        owners of its namespace and admins, or show it again."""
        if private:
            await self.redis.sadd(_keys.PRIVATE_SERVICES, qualified_name)
        else:
            await self.redis.srem(_keys.PRIVATE_SERVICES, qualified_name)
        await self.redis.publish(_keys.REGISTRY_EVENTS, f"{qualified_name}@visibility")

    async def manifests(self, qualified_name: str) -> dict[Version, ServiceManifest]:
        raw = await self.redis.hgetall(_keys.versions(qualified_name))
        return {Version.parse(v.decode()): ServiceManifest.from_json(m) for v, m in raw.items()}

    async def resolve(self, ref: ServiceRef) -> ServiceManifest:
        return resolve_in(ref, await self.manifests(ref.qualified_name), await self.services())


def resolve_in(ref: ServiceRef, manifests: dict[Version, ServiceManifest],
               services: list[str]) -> ServiceManifest:
    """The manifest ``ref`` selects, or NotFound listing what exists."""
    if not manifests:
        raise unknown_service(ref.qualified_name, services)
    version = ref.resolve(list(manifests))
    if version is None:
        known = [str(v) for v in sorted(manifests)]
        raise NotFound(f"{ref.qualified_name} has no version matching {ref.selector!r}; "
                       f"versions: {known}", versions=known)
    return manifests[version]


def unknown_service(qualified_name: str, services: list[str]) -> NotFound:
    """The 404 of a service that is not loaded (or that the caller may not see)."""
    return NotFound(f"unknown service {qualified_name}; services: {services[:50]}",
                    services=services[:50])


class CachedCatalog:
    """A gateway's view of the catalog: manifests cached per service and dropped when a
    registry event names the service (or when the event stream reconnects)."""

    def __init__(self, redis: Any) -> None:
        self.catalog = ServiceCatalog(redis)
        self.redis = redis
        self._manifests: dict[str, dict[Version, ServiceManifest]] = {}
        # (qualified name, selector) -> the manifest it resolved to, for the cached
        # manifests only: every call resolves its reference.
        self._resolved: dict[tuple[str, str], ServiceManifest] = {}
        self._services: list[str] | None = None
        self._private: frozenset[str] | None = None
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        ready = asyncio.Event()
        self._task = asyncio.create_task(self._listen(ready))
        await asyncio.wait_for(ready.wait(), timeout=10)

    async def stop(self) -> None:
        if self._task:
            self._task.cancel()

    async def _listen(self, ready: asyncio.Event) -> None:
        while True:
            try:
                pubsub = self.redis.pubsub()
                await pubsub.subscribe(_keys.REGISTRY_EVENTS)
                self.invalidate()
                ready.set()
                async for message in pubsub.listen():
                    if message["type"] == "message":
                        self.invalidate(message["data"].decode().split("@")[0])
            except asyncio.CancelledError:
                raise
            except Exception:
                log.warning("registry event stream lost; reconnecting", exc_info=True)
                self.invalidate()
                await asyncio.sleep(0.5)

    def invalidate(self, qualified_name: str | None = None) -> None:
        self._services = None
        self._private = None
        if qualified_name is None:
            self._manifests.clear()
            self._resolved.clear()
        else:
            self._manifests.pop(qualified_name, None)
            for key in [k for k in self._resolved if k[0] == qualified_name]:
                del self._resolved[key]

    async def services(self) -> list[str]:
        if self._services is None:
            self._services = await self.catalog.services()
        return self._services

    async def manifests(self, qualified_name: str) -> dict[Version, ServiceManifest]:
        cached = self._manifests.get(qualified_name)
        if cached is None:
            cached = await self.catalog.manifests(qualified_name)
            if cached:  # unknown names are not cached: they may be loaded any moment
                self._manifests[qualified_name] = cached
        return cached

    async def private(self) -> frozenset[str]:
        if self._private is None:
            self._private = await self.catalog.private()
        return self._private

    async def visible(self, identity: Identity, qualified_name: str) -> bool:
        """May ``identity`` see ``qualified_name``? Public services and unknown names are
        visible (the latter 404 on their own); private ones only to owners and admins."""
        if identity.is_admin or qualified_name not in await self.private():
            return True
        owners = await self.redis.smembers(_keys.owners(qualified_name.partition("/")[0]))
        return identity.name.encode() in owners

    async def visible_services(self, identity: Identity) -> list[str]:
        """The loaded services ``identity`` may see."""
        private = await self.private()
        return [s for s in await self.services()
                if s not in private or await self.visible(identity, s)]

    async def resolve(self, ref: ServiceRef, identity: Identity | None = None) -> ServiceManifest:
        """The manifest ``ref`` selects. With ``identity``, as that identity sees the
        catalog: a private service it may not see is a 404 like an unknown one. Without,
        the platform's own view (the controller, the autoscaler)."""
        if identity is not None and not await self.visible(identity, ref.qualified_name):
            raise unknown_service(ref.qualified_name, await self.visible_services(identity))
        key = (ref.qualified_name, ref.selector)
        resolved = self._resolved.get(key)
        if resolved is not None:
            return resolved
        manifests = await self.manifests(ref.qualified_name)
        if ref.selector != LATEST and ref.is_exact and Version.parse(ref.selector) not in \
                manifests:
            self.invalidate(ref.qualified_name)  # a pinned version may be brand new
            manifests = await self.manifests(ref.qualified_name)
        if not manifests:
            raise unknown_service(ref.qualified_name, await self.services() if identity is None
                                  else await self.visible_services(identity))
        resolved = resolve_in(ref, manifests, [])
        if self._manifests.get(ref.qualified_name) is manifests:  # dropped with them
            self._resolved[key] = resolved
        return resolved
