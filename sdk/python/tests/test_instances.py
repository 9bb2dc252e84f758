"""A worker's service instances (contract 3 of DESIGN.md): one per distinct read-only
mapping, its ``@startup`` run once, and a bounded LRU of them."""

from __future__ import annotations

from pathlib import Path

from brass import DataResource, Service, String, data_resource, output, startup
from brass._instances import InstancePool

STARTED: list[str] = []  # the mapping each startup ran for, in order


@data_resource("models", type="binary")
class Models(Service):
    version = "1.0.0"

    @startup
    def load(self) -> None:
        models = self.data_resources["models"]
        STARTED.append(f"{models.dataset}@{models.version}")

    @output(String, "models")
    def describe(self) -> str:
        return str(self.data_resources["models"].dataset)


def _mapping(dataset: str, version: int, root: Path) -> dict[str, DataResource]:
    return {"models": DataResource("models", dataset, version, root)}


def test_pool_past_its_bound_evicts_the_least_recently_used_instance(tmp_path: Path) -> None:
    STARTED.clear()
    kitchen = _mapping("lab/kitchen", 1, tmp_path)
    kitchen_v2 = _mapping("lab/kitchen", 2, tmp_path)  # another version: another mapping
    tools = _mapping("lab/tools", 1, tmp_path)
    pool = InstancePool(Models, capacity=2)
    first = pool.get(kitchen)
    evicted = pool.get(kitchen_v2)
    assert pool.get(kitchen) is first  # now the most recently used
    pool.get(tools)  # past the bound: kitchen_v2, the least recently used, goes
    assert STARTED == ["lab/kitchen@1", "lab/kitchen@2", "lab/tools@1"]

    assert pool.get(kitchen) is first  # kept: its startup does not run again
    assert STARTED == ["lab/kitchen@1", "lab/kitchen@2", "lab/tools@1"]
    again = pool.get(kitchen_v2)  # evicted: a new instance, its startup runs again
    assert again is not evicted
    assert STARTED == ["lab/kitchen@1", "lab/kitchen@2", "lab/tools@1", "lab/kitchen@2"]
    assert pool.get(kitchen) is first and pool.get(kitchen_v2) is again
    assert len(STARTED) == 4
