"""Identities and API tokens (contract 7 of DESIGN.md).

A token is 256 random bits shown once; Redis keeps only its SHA-256 digest (a slow password
hash per request would cost more than the whole call). Every request resolves to an
``Identity``, and every decision goes through ``authorize(identity, action, resource)``.

A method's own calls to other services (``self.call``) go through a gateway like any call,
authenticated by a *call credential* the gateway signed into the request: the end-user's
name, the call's deadline and the chain of services, under an HMAC only gateways can make.
The worker never sees a token, and its calls carry the end-user's identity, not its own.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from functools import lru_cache
from typing import Any

from brass import _keys
from brass._exceptions import Forbidden, NotFound, Unauthorized


class Action(str, Enum):
    CALL = "call"
    LOAD = "load"
    DATASET_READ = "dataset-read"
    DATASET_WRITE = "dataset-write"
    ADMIN = "admin"


@dataclass(frozen=True)
class Identity:
    name: str
    scopes: frozenset[str] = field(default_factory=frozenset)
    # For a service's own call (self.call) on behalf of ``name``: the services the call
    # came through, and the deadline of the call that made it (ms since the epoch).
    chain: tuple[str, ...] = ()
    deadline_ms: int = 0

    @property
    def is_admin(self) -> bool:
        return Action.ADMIN.value in self.scopes


ANONYMOUS = Identity("anonymous", frozenset({Action.CALL.value, Action.DATASET_READ.value}))


# A gateway remembers what a token resolved to for a few seconds: one Redis round trip per
# call would cost more than the rest of authentication. Revocation takes effect after this.
IDENTITY_CACHE_S = 5.0
IDENTITY_CACHE_SIZE = 10_000
TOKEN_ID_LENGTH = 12
MAX_CACHED_TOKEN = 64  # "brs_" and 43 characters; longer ones are cached by their digest


CALL_CREDENTIAL_PREFIX = "brc1."


@lru_cache(maxsize=4096)
def _claims_around_deadline(identity: str, chain: tuple[str, ...]) -> tuple[str, str]:
    """The JSON of a credential's claims before and after its deadline: every call signs
    one, and only the deadline changes between the calls of one caller and route."""
    return (f'{{"i":{json.dumps(identity)},"d":',
            f',"c":{json.dumps(list(chain), separators=(",", ":"))}}}')


@lru_cache(maxsize=8)
def _keyed_mac(secret: bytes) -> Any:
    # copied per use: naming the digest on each hmac.digest costs OpenSSL a lookup
    return hmac.new(secret, digestmod=hashlib.sha256)


def _mac(secret: bytes, claims: bytes) -> str:
    mac = _keyed_mac(secret).copy()
    mac.update(claims)
    return str(mac.hexdigest())


def sign_call_credential(secret: bytes, identity: str, deadline_ms: int,
                         chain: list[str]) -> str:
    """What a worker presents to the gateway for the calls its method makes: the end-user
    it acts for, until the call's deadline, through ``chain``. Only gateways know
    ``secret``, so a worker can neither forge one nor stretch it past its call."""
    before, after = _claims_around_deadline(identity, tuple(chain))
    claims = base64.urlsafe_b64encode(f"{before}{int(deadline_ms)}{after}".encode())
    return f"{CALL_CREDENTIAL_PREFIX}{claims.decode()}.{_mac(secret, claims)}"


def verify_call_credential(secret: bytes, credential: str) -> Identity | None:
    """The identity a call credential stands for (call scope only), None if it is not
    one a gateway signed; Unauthorized once its call's deadline has passed."""
    claims, _, mac = credential.removeprefix(CALL_CREDENTIAL_PREFIX).rpartition(".")
    expected = _mac(secret, claims.encode())
    if not hmac.compare_digest(expected, mac):
        return None
    record = json.loads(base64.urlsafe_b64decode(claims))
    if record["d"] and record["d"] < time.time() * 1000:
        raise Unauthorized("the credential of this service-to-service call expired with the "
                           "call that made it")
    return Identity(record["i"], frozenset({Action.CALL.value}), tuple(record["c"]),
                    int(record["d"]))


def token_digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    return "brs_" + secrets.token_urlsafe(32)


class TokenStore:
    """Token digests in a Redis hash (sync or asyncio client; the methods are awaitable only
    with an asyncio client, so each has a sync twin for the CLI and ``brass up``)."""

    def __init__(self, redis: Any) -> None:
        self.redis = redis
        self._cache: dict[str, tuple[float, Identity | None]] = {}

    @staticmethod
    def _record(name: str, scopes: set[str]) -> str:
        return json.dumps({"name": name, "scopes": sorted(scopes), "created": time.time()})

    def create_sync(self, name: str, scopes: set[str], token: str | None = None) -> str:
        token = token or new_token()
        self.redis.hset(_keys.TOKENS, token_digest(token), self._record(name, scopes))
        return token

    def exists_sync(self, token: str) -> bool:
        return bool(self.redis.hexists(_keys.TOKENS, token_digest(token)))

    # -- management (asyncio client): tokens are named by the first 12 hex digits of their
    # digest, which is all that is ever shown of them after creation.
    async def create(self, name: str, scopes: set[str]) -> tuple[str, str]:
        """A new token (returned once, never stored) and its id."""
        token = new_token()
        await self.redis.hset(_keys.TOKENS, token_digest(token), self._record(name, scopes))
        return token, token_digest(token)[:TOKEN_ID_LENGTH]

    async def list(self) -> list[dict[str, Any]]:
        records = await self.redis.hgetall(_keys.TOKENS)
        return sorted(({"id": digest.decode()[:TOKEN_ID_LENGTH], **json.loads(raw)}
                       for digest, raw in records.items()), key=lambda r: r["created"])

    async def revoke(self, token_id: str) -> dict[str, Any]:
        """Remove the token whose id is ``token_id`` (NotFound if none, or several match)."""
        matches = [d for d in await self.redis.hkeys(_keys.TOKENS)
                   if d.decode().startswith(token_id)]
        if len(token_id) < 8 or len(matches) != 1:
            raise NotFound(f"no single token has id {token_id!r}; 'brass token list' shows "
                           "the ids")
        record = json.loads(await self.redis.hget(_keys.TOKENS, matches[0]))
        await self.redis.hdel(_keys.TOKENS, matches[0])
        self._cache.clear()
        return {"id": token_id, **record}

    async def identify(self, token: str | None) -> Identity | None:
        if not token:
            return None
        # Remembered by the token itself (hashing it on every call cost more than the rest),
        # unless it is longer than a real one: a flood of long junk is not kept whole.
        key = token if len(token) <= MAX_CACHED_TOKEN else token_digest(token)
        cached = self._cache.get(key)
        now = time.monotonic()
        if cached is not None and cached[0] > now:
            return cached[1]
        raw = await self.redis.hget(_keys.TOKENS, token_digest(token))
        identity = None
        if raw is not None:
            record = json.loads(raw)
            identity = Identity(record["name"], frozenset(record["scopes"]))
        if len(self._cache) >= IDENTITY_CACHE_SIZE:
            self._cache.clear()
        # Unknown tokens are cached too, so a flood of bad tokens cannot hammer Redis.
        self._cache[key] = (now + IDENTITY_CACHE_S, identity)
        return identity


# Whether an identity owns a namespace. Datasets belong to the owners of their namespace
# (``dataset_access.NamespaceOwners`` reads them from Redis before deciding).
OwnerCheck = Callable[[Identity, str], bool]


def authorize(identity: Identity | None, action: Action, resource: str,
              owns: OwnerCheck | None = None) -> Identity:
    """The identity, if it may perform ``action`` on ``resource``; else Unauthorized or
    Forbidden. The one place where access is decided. With ``owns``, the identity must also
    own the namespace of ``resource`` (``ns/name[@version]``); admins may do everything."""
    if identity is None:
        raise Unauthorized("missing or unknown API token: send 'Authorization: Bearer <token>'"
                           " (brass up writes one to ~/.brass/token)")
    if identity.is_admin:
        return identity
    if action.value not in identity.scopes:
        raise Forbidden(f"{identity.name} may not {action.value} {resource}")
    namespace = resource.partition("/")[0]
    if owns is not None and not owns(identity, namespace):
        raise Forbidden(f"{identity.name} may not {action.value} {resource}: namespace "
                        f"{namespace!r} belongs to its owners; one of them or an admin can "
                        f"add {identity.name} to them")
    return identity
