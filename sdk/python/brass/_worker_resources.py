"""A worker's data resources (contract 3 of DESIGN.md): the datasets of a call's mapping,
materialised read-only or attached writable, and the writable ones' changes committed once
per request."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import _keys
from ._references import DatasetRef
from ._resources import DataResource, WritableResource

if TYPE_CHECKING:
    from ._worker import WorkerConfig

# A request's commit record while its commit is under way (then: the version it made).
COMMIT_STARTED = b"started"


class WorkerResources:
    def __init__(self, config: WorkerConfig, redis: Any) -> None:
        self.config, self.redis = config, redis
        self._datasets: Any = None  # (store, materializer), opened on first use

    def _access(self) -> Any:
        if self._datasets is None:
            from brass_registry.datasets import open_dataset_store
            from brass_registry.materialize import LocalMaterializer

            store = open_dataset_store(self.config.datasets_dir or self.config.home / "datasets")
            self._datasets = (store, LocalMaterializer(
                store.blobs, self.config.cache_dir or self.config.home / "cache" / "datasets"))
        return self._datasets

    def attach(self, mapping: dict[str, Any]) -> tuple[dict[str, DataResource],
                                                        dict[str, WritableResource]]:
        readonly: dict[str, DataResource] = {}
        writable: dict[str, WritableResource] = {}
        if not mapping:
            return readonly, writable
        from brass._references import DatasetRef

        store, materializer = self._access()
        for name, target in mapping.items():
            version = store.resolve(DatasetRef.parse(f"{target['dataset']}@{target['version']}"))
            root = materializer.materialize(version)
            if target.get("writable"):
                resource = WritableResource(name, str(version.qualified_name),
                                            version.version, root, writable=True)
                resource.committer = self._committer(resource)
                writable[name] = resource
            else:
                readonly[name] = DataResource(name, version.qualified_name, version.version,
                                              root)
        return readonly, writable

    def _committer(self, resource: WritableResource) -> Any:
        def commit(changes: list[Any]) -> tuple[int, Path]:
            store, materializer = self._access()
            version = store.commit(resource.dataset, resource.version, changes,
                                   message=f"checkpoint of {self.config.service}",
                                   author=self.config.service)
            return version.version, materializer.materialize(version)
        return commit

    def commit(self, writable: dict[str, WritableResource], rid: str) -> dict[str, int]:
        """Commit each writable resource's changes, once per request. A request's record says
        its commit started, then which version it made: a request redelivered after its first
        worker committed and died finds the version recorded, or, if that worker died between
        the commit and recording it, finds the version by its message (which names the
        request); either way it does not apply the same changes again."""
        committed = {}
        for name, resource in writable.items():
            if not resource.changes:
                committed[name] = resource.version  # a checkpoint may have moved it
                continue
            record = _keys.committed(self.config.service, rid, name)
            message = f"call {rid} of {self.config.service}"
            if not self.redis.set(record, COMMIT_STARTED, nx=True, ex=_keys.DONE_TTL_S):
                earlier = self.redis.get(record)
                landed = (int(earlier) if earlier not in (None, COMMIT_STARTED)
                          else self._landed(resource, message))
                if landed is not None:
                    committed[name] = landed
                    continue
            store, _ = self._access()
            version = store.commit(resource.dataset, resource.version,
                                   list(resource.changes.values()), message=message,
                                   author=self.config.service)
            self.redis.set(record, version.version, ex=_keys.DONE_TTL_S)
            committed[name] = version.version
        return committed

    def _landed(self, resource: WritableResource, message: str) -> int | None:
        """The version that a commit with ``message`` made on top of ``resource``'s version,
        if one did (newest first: a redelivered request comes soon after its worker died)."""
        store, _ = self._access()
        later = [n for n in store.versions(resource.dataset) if n > resource.version]
        for number in reversed(later):
            if store.resolve(DatasetRef.parse(f"{resource.dataset}@{number}")).message == message:
                return int(number)
        return None
