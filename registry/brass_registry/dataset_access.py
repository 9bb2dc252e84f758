"""Who may read and write which dataset.

Datasets belong to their namespace, and a namespace is owned by the identities in the
Redis set ``brass:namespace:{ns}:owners``. Owners (and admins) may push, tag and change
settings; anyone with the ``dataset-read`` scope may read a public dataset (the default),
only owners a private one, which to everyone else looks exactly like a dataset that does not
exist. A namespace that nobody owns yet is claimed by the first identity
that creates a dataset in it, as package registries do. The decision itself is
``identity.authorize`` with an owner check; this module only fetches what it needs.
"""

from __future__ import annotations

from typing import Any

from brass import _keys
from brass._exceptions import NotFound

from .datasets import FilesystemDatasetStore, unknown_dataset
from .identity import Action, Identity, OwnerCheck, authorize

# Claim an unowned namespace for ARGV[1]; answer the owners either way.
_CLAIM = """
if redis.call('SCARD', KEYS[1]) == 0 then
  redis.call('SADD', KEYS[1], ARGV[1])
end
return redis.call('SMEMBERS', KEYS[1])
"""


def owners_key(namespace: str) -> str:
    """Set of the identity names that own ``namespace``."""
    return _keys.owners(namespace)


def add_owner_sync(redis: Any, namespace: str, identity_name: str) -> None:
    """For admins, tests and ``brass up``: make ``identity_name`` an owner of ``namespace``."""
    redis.sadd(owners_key(namespace), identity_name)


def _names(raw: Any) -> frozenset[str]:
    return frozenset(m.decode() if isinstance(m, bytes) else str(m) for m in raw)


def _owned_by(owners: frozenset[str]) -> OwnerCheck:
    return lambda identity, _namespace: identity.name in owners


class NamespaceOwners:
    """The owner sets, through the gateway's asyncio Redis client."""

    def __init__(self, redis: Any) -> None:
        self.redis = redis

    async def get(self, namespace: str) -> frozenset[str]:
        return _names(await self.redis.smembers(owners_key(namespace)))

    async def claim(self, namespace: str, identity_name: str) -> frozenset[str]:
        return _names(await self.redis.eval(_CLAIM, 1, owners_key(namespace), identity_name))

    async def add(self, namespace: str, identity_name: str) -> None:
        await self.redis.sadd(owners_key(namespace), identity_name)


class DatasetAccess:
    """Reads and writes of datasets, decided for one identity. A private dataset is
    invisible to whoever may not read it: the same 404, with the same body, as a dataset
    that does not exist (the list of datasets in it holds only what the caller may read)."""

    def __init__(self, store: FilesystemDatasetStore, owners: NamespaceOwners) -> None:
        self.store = store
        self.owners = owners

    async def read(self, identity: Identity | None, resource: str) -> Identity:
        """May ``identity`` read the dataset ``resource`` (``ns/name[@version]``)? NotFound
        if it does not exist or is private to others."""
        qualified_name = resource.partition("@")[0]
        checked = authorize(identity, Action.DATASET_READ, resource)
        if not await self._visible(checked, qualified_name):
            raise await self.unknown(checked, qualified_name)
        return checked

    async def write(self, identity: Identity | None, resource: str,
                    claim: bool = False) -> Identity:
        """May ``identity`` change ``resource``? With ``claim``, an unowned namespace
        becomes the identity's and the dataset may be new; without, it must exist."""
        checked = authorize(identity, Action.DATASET_WRITE, resource)
        namespace = resource.partition("/")[0]
        owners = (await self.owners.claim(namespace, checked.name) if claim
                  else await self.owners.get(namespace))
        authorize(identity, Action.DATASET_WRITE, resource, _owned_by(owners))
        qualified_name = resource.partition("@")[0]
        if not claim and not qualified_name.endswith("/*") and \
                self.store.head(qualified_name) is None:
            raise await self.unknown(checked, qualified_name)
        return checked

    async def readable(self, identity: Identity | None, datasets: list[str]) -> list[str]:
        """The datasets of ``datasets`` that ``identity`` may read."""
        checked = authorize(identity, Action.DATASET_READ, "datasets")
        owned: dict[str, bool] = {}
        out = []
        for dataset in datasets:
            namespace = dataset.partition("/")[0]
            if checked.is_admin or self.store.is_public(dataset):
                out.append(dataset)
                continue
            if namespace not in owned:
                owned[namespace] = checked.name in await self.owners.get(namespace)
            if owned[namespace]:
                out.append(dataset)
        return out

    async def unknown(self, identity: Identity, qualified_name: str) -> NotFound:
        """The 404 of a dataset that does not exist, as ``identity`` would see it."""
        names = await self.readable(identity, self.store.list_datasets())
        return unknown_dataset(self.store.root, qualified_name, names)

    async def _visible(self, identity: Identity, qualified_name: str) -> bool:
        if self.store.head(qualified_name) is None:
            return False
        if identity.is_admin or self.store.is_public(qualified_name):
            return True
        return identity.name in await self.owners.get(qualified_name.partition("/")[0])
