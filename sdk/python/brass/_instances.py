"""Where a worker's service instances come from: the class named by an entry point, and one
instance per distinct read-only mapping, its ``@startup`` run once (contract 3 of
DESIGN.md)."""

from __future__ import annotations

import importlib
from collections import OrderedDict
from typing import Any

from ._context import CallContext
from ._resources import DataResource
from ._service import Service, startup_methods


def load_service_class(entry: str) -> type[Service]:
    """The Service subclass named by ``package.module:Class``."""
    module_name, _, attr = entry.partition(":")
    if not module_name or not attr:
        raise ValueError(f"entry {entry!r}: expected 'package.module:Class'")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not (isinstance(obj, type) and issubclass(obj, Service)):
        raise TypeError(f"entry {entry!r} is not a brass.Service subclass")
    return obj


class InstancePool:
    """One service instance per distinct read-only mapping, with ``@startup`` run once for
    each (contract 3); least recently used instances are dropped beyond ``capacity``."""

    def __init__(self, cls: type[Service], capacity: int) -> None:
        self.cls = cls
        self.capacity = capacity
        self.instances: OrderedDict[tuple[Any, ...], Service] = OrderedDict()

    def get(self, readonly: dict[str, DataResource]) -> Service:
        key = tuple(sorted((n, r.dataset, r.version) for n, r in readonly.items()))
        instance = self.instances.get(key)
        if instance is not None:
            self.instances.move_to_end(key)
            return instance
        instance = self.cls()
        instance.data_resources.update(readonly)
        object.__setattr__(instance, "_brass_context",
                           CallContext(request_id="startup", method="@startup", in_startup=True))
        try:
            for name in startup_methods(self.cls):
                getattr(instance, name)()
        finally:
            object.__setattr__(instance, "_brass_context", None)
        self.instances[key] = instance
        while len(self.instances) > self.capacity:
            self.instances.popitem(last=False)
        return instance

    def discard(self, instance: Service) -> None:
        for key, value in list(self.instances.items()):
            if value is instance:
                del self.instances[key]
