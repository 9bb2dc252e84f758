"""A worker's data resources (contract 3 of DESIGN.md): the datasets of a call's mapping,
materialised read-only or attached writable, and the writable ones' changes committed once
per request."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import _keys
from ._references import DatasetRef
from ._resources import Change, DataResource, WritableResource

if TYPE_CHECKING:
    from ._worker import WorkerConfig

# A request's commit (or checkpoint) record while the commit is under way, followed by
# ":<the dataset's head then>"; once it is made, the record is the version it made.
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

    def attach(self, mapping: dict[str, Any], rid: str, resume: bool = False
               ) -> tuple[dict[str, DataResource], dict[str, WritableResource]]:
        """The resources of a call's mapping. With ``resume`` (the request may have run
        before: redelivered, or sent again with its id), a writable one that the request
        checkpointed is attached at its last checkpoint, so the call goes on from there."""
        readonly: dict[str, DataResource] = {}
        writable: dict[str, WritableResource] = {}
        if not mapping:
            return readonly, writable
        store, materializer = self._access()
        for name, target in mapping.items():
            version = store.resolve(DatasetRef.parse(f"{target['dataset']}@{target['version']}"))
            if target.get("writable"):
                resumed = self._checkpoint_of(rid, name, version.qualified_name,
                                              version.version) if resume else None
                if resumed is not None:
                    version = store.resolve(DatasetRef.parse(
                        f"{version.qualified_name}@{resumed}"))
                resource = WritableResource(name, str(version.qualified_name),
                                            version.version, materializer.materialize(version),
                                            writable=True)
                resource.committer = self._committer(resource, rid)
                writable[name] = resource
            else:
                readonly[name] = DataResource(name, version.qualified_name, version.version,
                                              materializer.materialize(version))
        return readonly, writable

    def _checkpoint_of(self, rid: str, name: str, dataset: str, base: int) -> int | None:
        """The version of the request's last checkpoint of resource ``name`` on top of
        ``base``, if it made one: recorded, or found by its message (its worker died
        before recording it, or the record, kept an hour, expired in a long call)."""
        record = self.redis.get(_keys.checkpointed(self.config.service, rid, name))
        message = self._checkpoint_message(rid)
        found = self._recorded(record, dataset, base, message)
        # none after the head of a checkpoint under way: an earlier one may have landed
        return found if found is not None else self._landed(dataset, base, message)

    def _checkpoint_message(self, rid: str) -> str:
        return f"checkpoint of call {rid} of {self.config.service}"

    def _commit_message(self, rid: str) -> str:
        return f"call {rid} of {self.config.service}"

    def _started(self, dataset: str) -> bytes:
        """The record of a commit under way on ``dataset``: what it made is after the head
        it names."""
        store, _ = self._access()
        return COMMIT_STARTED + b":%d" % max(store.versions(dataset), default=0)

    def _committer(self, resource: WritableResource,
                   rid: str) -> Callable[[list[Change]], tuple[int, Path]]:
        record = _keys.checkpointed(self.config.service, rid, resource.name)

        def commit(changes: list[Change]) -> tuple[int, Path]:
            store, materializer = self._access()
            self.redis.set(record, self._started(resource.dataset), ex=_keys.DONE_TTL_S)
            version = store.commit(resource.dataset, resource.version, changes,
                                   message=self._checkpoint_message(rid),
                                   author=self.config.service)
            self.redis.set(record, version.version, ex=_keys.DONE_TTL_S)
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
            message = self._commit_message(rid)
            started = self._started(resource.dataset)
            if not self.redis.set(record, started, nx=True, ex=_keys.DONE_TTL_S):
                landed = self._recorded(self.redis.get(record), resource.dataset,
                                        resource.version, message)
                if landed is not None:
                    committed[name] = landed
                    continue
                self.redis.set(record, started, ex=_keys.DONE_TTL_S)
            store, _ = self._access()
            version = store.commit(resource.dataset, resource.version,
                                   list(resource.changes.values()), message=message,
                                   author=self.config.service)
            self.redis.set(record, version.version, ex=_keys.DONE_TTL_S)
            committed[name] = version.version
        return committed

    def _recorded(self, record: bytes | None, dataset: str, base: int,
                  message: str) -> int | None:
        """The version a commit record names: the one it made or, for a commit that was
        under way (its worker may have died between committing and recording), the one
        with ``message`` after the head the record names; None if none landed."""
        if record is None:
            return None
        if not record.startswith(COMMIT_STARTED):
            return int(record)
        head = record.partition(b":")[2]
        return self._landed(dataset, max(base, int(head)) if head else base, message)

    def _landed(self, dataset: str, after: int, message: str) -> int | None:
        """The newest version after ``after`` that a commit with ``message`` made, if one
        did (a redelivered request comes soon after its worker died)."""
        store, _ = self._access()
        later = [n for n in store.versions(dataset) if n > after]
        for number in reversed(later):
            if store.resolve(DatasetRef.parse(f"{dataset}@{number}")).message == message:
                return int(number)
        return None
