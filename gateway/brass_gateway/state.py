"""What one gateway process holds while it runs."""

from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

from brass import _keys
from brass._exceptions import NotFound
from brass._payloads import FilePayloadStore, PayloadStore
from brass._types import TypeSpec, parse_type_name
from brass_registry.catalog import CachedCatalog
from brass_registry.datasets import FilesystemDatasetStore
from brass_registry.identity import (
    ANONYMOUS,
    CALL_CREDENTIAL_PREFIX,
    Identity,
    TokenStore,
    sign_call_credential,
    verify_call_credential,
)

from .broker import Broker
from .limits import Limits
from .logs import AccessLog
from .metrics import GatewayMetrics
from .payload_pool import PayloadPool
from .settings import GatewaySettings


@dataclass
class GatewayState:
    settings: GatewaySettings
    redis: Any
    catalog: CachedCatalog
    broker: Broker
    payloads: PayloadStore
    tokens: TokenStore
    datasets: FilesystemDatasetStore
    metrics: GatewayMetrics
    access_log: AccessLog = field(default_factory=AccessLog)
    limits: Limits | None = None
    call_secret: bytes | None = None
    pool: PayloadPool | None = None  # payload files kept for reuse (file payloads only)
    _materializer: Any = None
    _transfer: Any = None

    @property
    def materializer(self) -> Any:
        """The worker cache's materializer when ``settings.materialize_cache`` is set."""
        if self._materializer is None and self.settings.materialize_cache is not None:
            from brass_registry.blobs import blob_store_from_env
            from brass_registry.materialize import LocalMaterializer

            # the configured object store (S3 too), as the workers' own materializer has it
            blobs = blob_store_from_env(self.settings.home / "datasets")
            self._materializer = LocalMaterializer(blobs, self.settings.materialize_cache)
        return self._materializer

    @property
    def transfer_server(self) -> Any:
        """This process's same-host transfer socket (``brass_registry.local_transfer``);
        ``close`` removes it. NotFound when the settings turn it off."""
        if not self.settings.transfer_socket:
            raise NotFound("this gateway offers no same-host transfer socket "
                           "(BRASS_TRANSFER_SOCKET=0); push and pull over HTTP")
        if self._transfer is None:
            from brass_registry.local_transfer import TransferServer

            self._transfer = TransferServer(self.settings.home / "transfer",
                                            self.settings.home / "datasets")
        return self._transfer

    def close(self) -> None:
        if self._transfer is not None:
            self._transfer.close()
        if self.pool is not None:
            self.pool.close()

    def __post_init__(self) -> None:
        if self.pool is None and isinstance(self.payloads, FilePayloadStore):
            self.pool = PayloadPool(self.payloads)
        if self.limits is None:
            self.limits = Limits(self.settings.rate_per_s, self.settings.rate_burst,
                                 self.settings.max_queue)

    async def identify(self, authorization: str | None) -> Identity | None:
        token = None
        if authorization and authorization.lower().startswith("bearer "):
            token = authorization[7:].strip()
        if token and token.startswith(CALL_CREDENTIAL_PREFIX):
            return verify_call_credential(await self.secret(), token)
        identity = await self.tokens.identify(token)
        if identity is None and self.settings.allow_anonymous and not token:
            return ANONYMOUS
        return identity


    async def secret(self) -> bytes:
        """The key of call credentials, shared by every gateway through Redis (where no
        worker's Redis user reaches it)."""
        if self.call_secret is None:
            await self.redis.set(_keys.CALL_SECRET, secrets.token_hex(32), nx=True)
            self.call_secret = bytes(await self.redis.get(_keys.CALL_SECRET))
        return self.call_secret

    async def call_credential(self, identity: Identity, deadline_ms: int,
                              chain: list[str]) -> str:
        return sign_call_credential(await self.secret(), identity.name, deadline_ms, chain)


@lru_cache(maxsize=1024)
def type_of(name: str) -> TypeSpec:
    return parse_type_name(name)


def make_payload_store(settings: GatewaySettings, redis_sync: Any) -> PayloadStore:
    if settings.payload_dir is not None:
        return FilePayloadStore(settings.payload_dir)
    from brass._payloads import RedisPayloadStore

    return RedisPayloadStore(redis_sync)
