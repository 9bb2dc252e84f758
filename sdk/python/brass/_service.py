"""The implementer API: ``Service`` and its decorators (chapter 6 of the source).

The decorators only record metadata and return what they were given; nothing runs at import
time. ``@input``/``@output`` stack bottom-up, so each prepends its parameter and the
recorded order is the order written in the source, top to bottom.
"""

from __future__ import annotations

import builtins
import inspect
import keyword
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

from ._exceptions import Cancelled, DeclarationError, StatelessnessError
from ._manifest import (
    DataResourceManifest,
    MethodManifest,
    Parameter,
    ResourceType,
    Runtime,
    ServiceManifest,
)
from ._types import TypeSpec, as_type_spec

F = TypeVar("F", bound=Callable[..., Any])
C = TypeVar("C", bound=type)
_METHOD_ATTR = "__brass_method__"
_STARTUP_ATTR = "__brass_startup__"
_RESOURCES_ATTR = "__brass_resources__"
RESERVED_METHOD_NAMES = frozenset({"call", "caller", "progress", "data_resources", "cancelled"})


@dataclass
class ParamSpec:
    name: str
    type: TypeSpec
    doc: str = ""


@dataclass
class MethodSpec:
    """What ``@input``/``@output`` recorded on one method."""

    name: str
    inputs: list[ParamSpec] = field(default_factory=list)
    outputs: list[ParamSpec] = field(default_factory=list)

    def manifest(self, doc: str) -> MethodManifest:
        return MethodManifest(
            name=self.name, doc=doc,
            inputs=[Parameter(name=p.name, type=p.type.type_name, doc=p.doc) for p in self.inputs],
            outputs=[Parameter(name=p.name, type=p.type.type_name, doc=p.doc)
                     for p in self.outputs])


def _check_name(name: Any, what: str, where: str) -> str:
    if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
        raise DeclarationError(f"{where}: {what} name {name!r} must be a Python identifier")
    return name


def _method_spec(func: Any, decorator: str) -> MethodSpec:
    if not inspect.isfunction(func):
        raise DeclarationError(f"@{decorator} must decorate a method (a def inside a Service),"
                               f" got {func!r}")
    if getattr(func, _STARTUP_ATTR, False):
        raise DeclarationError(f"method {func.__name__!r}: @startup cannot also be a served "
                               "method")
    spec = getattr(func, _METHOD_ATTR, None)
    if spec is None:
        if func.__name__.startswith("_") or func.__name__ in RESERVED_METHOD_NAMES:
            raise DeclarationError(f"method {func.__name__!r}: names starting with '_' and "
                                   f"{sorted(RESERVED_METHOD_NAMES)} are reserved")
        spec = MethodSpec(func.__name__)
        setattr(func, _METHOD_ATTR, spec)
    return spec


def _param(type_: Any, name: Any, doc: str, func: Any, decorator: str,
           existing: list[ParamSpec]) -> ParamSpec:
    where = f"method {getattr(func, '__name__', func)!r}"
    _check_name(name, decorator, where)
    try:
        spec = as_type_spec(type_)
    except TypeError as exc:
        raise DeclarationError(f"{where}: @{decorator}({name!r}): {exc}") from None
    if any(p.name == name for p in existing):
        raise DeclarationError(f"{where}: {decorator} {name!r} is declared twice")
    return ParamSpec(name, spec, doc)


def input(type_: Any, name: str, doc: str = "") -> Callable[[F], F]:
    """Declare an input of a method: ``@input(PointCloud, 'point_cloud')``."""

    def record(func: F) -> F:
        spec = _method_spec(func, "input")
        spec.inputs.insert(0, _param(type_, name, doc, func, "input", spec.inputs))
        return func

    return record


def output(type_: Any, name: str, doc: str = "") -> Callable[[F], F]:
    """Declare an output of a method: ``@output(Pose[...], 'poses')``."""

    def record(func: F) -> F:
        spec = _method_spec(func, "output")
        spec.outputs.insert(0, _param(type_, name, doc, func, "output", spec.outputs))
        return func

    return record


def startup(func: F) -> F:
    """Mark a method that builds caches once per worker and read-only data mapping."""
    if not inspect.isfunction(func):
        raise DeclarationError(f"@startup must decorate a method, got {func!r}")
    if hasattr(func, _METHOD_ATTR):
        raise DeclarationError(f"method {func.__name__!r}: @startup cannot also be a served "
                               "method")
    setattr(func, _STARTUP_ATTR, True)
    return func


def data_resource(name: str, type: str = "binary", writable: bool = False,
                  doc: str = "") -> Callable[[C], C]:
    """Declare a data resource the end-user maps to a dataset per connection."""

    def record(cls: C) -> C:
        where = f"service {getattr(cls, '__name__', cls)!r}"
        if not (isinstance(cls, builtins.type) and issubclass(cls, Service)):
            raise DeclarationError(f"@data_resource must decorate a Service subclass, got "
                                   f"{cls!r}")
        _check_name(name, "data resource", where)
        try:
            kind = ResourceType(type)
        except ValueError:
            raise DeclarationError(f"{where}: data resource {name!r} has type {type!r}; "
                                   f"expected one of {[t.value for t in ResourceType]}") from None
        own = list(cls.__dict__.get(_RESOURCES_ATTR, ()))
        if any(r.name == name for r in own):
            raise DeclarationError(f"{where}: data resource {name!r} is declared twice")
        resource = DataResourceManifest(name=name, type=kind, writable=writable, doc=doc)
        setattr(cls, _RESOURCES_ATTR, (resource, *own))
        return cls

    return record


class Service:
    """Base class of every Brass service.

    Inside a method: ``self.data_resources[name]`` gives the mapped resources,
    ``self.progress(fraction, message)`` reports progress of a job (and raises ``Cancelled``
    when the job was cancelled), and ``self.call(service, method, ...)`` calls another
    service.
    Methods must not rebind or add attributes of ``self``: only ``@startup`` may.
    """

    data_resources: dict[str, Any]

    def __init__(self) -> None:
        object.__setattr__(self, "data_resources", {})
        object.__setattr__(self, "_brass_context", None)

    def __setattr__(self, name: str, value: Any) -> None:
        context = self.__dict__.get("_brass_context")
        if context is not None and not context.in_startup:
            raise StatelessnessError(
                f"method {context.method!r} of {type(self).__name__} set attribute "
                f"{name!r}: services must be stateless (only @startup may set attributes; "
                "store lasting data in a writable data resource)")
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        context = self.__dict__.get("_brass_context")
        if context is not None and not context.in_startup:
            raise StatelessnessError(
                f"method {context.method!r} of {type(self).__name__} deleted attribute "
                f"{name!r}: services must be stateless")
        object.__delattr__(self, name)

    def progress(self, fraction: float, message: str = "") -> None:
        """Report progress of the running call in [0, 1]; raises Cancelled if cancelled."""
        context = self.__dict__.get("_brass_context")
        if context is None:
            return
        context.report_progress(min(max(float(fraction), 0.0), 1.0), message)
        if context.is_cancelled():
            raise Cancelled(f"job {context.request_id} was cancelled")

    @property
    def caller(self) -> str:
        """The identity the running call is made for (the end-user, also through
        service-to-service calls and pipelines)."""
        context = self.__dict__.get("_brass_context")
        return context.identity if context is not None else ""

    @property
    def cancelled(self) -> bool:
        context = self.__dict__.get("_brass_context")
        return bool(context is not None and context.is_cancelled())


    def call(self, service: str, method: str, *args: Any, timeout_s: float | None = None,
             **kwargs: Any) -> Any:
        """Call another service's method from inside a method: ``self.call('brass/
        pointcloud_filter', 'crop', cloud, ...)``. The end-user's identity and the deadline
        carry over; outputs come back as from ``brass.connect``."""
        context = self.__dict__.get("_brass_context")
        if context is None:
            raise StatelessnessError("self.call is only available while serving a call")
        return context.call(service, method, args, kwargs, timeout_s)


def method_specs(cls: type) -> list[MethodSpec]:
    """The served methods of a service class, in definition order (bases first)."""
    seen: dict[str, MethodSpec] = {}
    for klass in reversed(cls.__mro__):
        for attr, value in vars(klass).items():
            spec = getattr(value, _METHOD_ATTR, None)
            if isinstance(spec, MethodSpec):
                seen[attr] = spec
    return list(seen.values())


def startup_methods(cls: type) -> list[str]:
    names: dict[str, None] = {}
    for klass in reversed(cls.__mro__):
        for attr, value in vars(klass).items():
            if getattr(value, _STARTUP_ATTR, False):
                names[attr] = None
    return list(names)


def resource_manifests(cls: type) -> list[DataResourceManifest]:
    resources: dict[str, DataResourceManifest] = {}
    for klass in reversed(cls.__mro__):
        for resource in klass.__dict__.get(_RESOURCES_ATTR, ()):
            resources[resource.name] = resource
    return list(resources.values())


def build_manifest(cls: type, namespace: str, name: str, version: str | None = None,
                   runtime: Runtime | None = None) -> ServiceManifest:
    """The manifest of a Service subclass; ``version`` defaults to ``cls.version``."""
    if not (isinstance(cls, type) and issubclass(cls, Service)):
        raise DeclarationError(f"{cls!r} is not a brass.Service subclass")
    methods = method_specs(cls)
    if not methods:
        raise DeclarationError(f"service {cls.__name__!r} declares no method: decorate at "
                               "least one with @input or @output")
    entry = f"{cls.__module__}:{cls.__qualname__}"
    return ServiceManifest(
        namespace=namespace, name=name,
        version=version or str(getattr(cls, "version", "0.1.0")),
        doc=inspect.cleandoc(cls.__dict__.get("__doc__") or ""),
        methods=[m.manifest(inspect.getdoc(getattr(cls, m.name)) or "") for m in methods],
        data_resources=resource_manifests(cls),
        runtime=runtime or Runtime(entry=entry, network=bool(getattr(cls, "network", False))))
