"""Pipelines: a DAG of service method calls run server-side (chapter 6 of the source: a
self-occlusion filter feeding instance recognition without the cloud returning to the robot).

A ``PipelineSpec`` is plain JSON: pipeline inputs, steps (``service`` reference, ``method``,
and for each step input a *wire*: ``"inputs.<name>"`` or ``"<step>.<output>"``, or a constant
``{"const": value}``), and pipeline outputs wired the same way. ``check_pipeline`` validates
the graph against the manifests of the services it calls: every wire's type must equal the
input it feeds (a mismatch names both ends), and the steps must form a DAG. ``Pipeline`` is
the Python way to write one.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ._exceptions import ValidationError
from ._manifest import DataResourceManifest, MethodManifest, Parameter, ServiceManifest
from ._references import ServiceRef
from ._types import as_type_spec, parse_type_name

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
PIPELINE_INPUTS = "inputs"


class Constant(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    const: Any


class Step(BaseModel):
    """One call: ``service`` (``ns/name@version``), ``method``, and where each input comes
    from. ``timeout_s`` bounds this step alone."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    service: str
    method: str
    inputs: dict[str, str | Constant] = Field(default_factory=dict)
    timeout_s: float | None = Field(default=None, gt=0)

    @field_validator("name")
    @classmethod
    def _name(cls, value: str) -> str:
        if not _NAME.match(value) or value == PIPELINE_INPUTS:
            raise ValueError(f"step name {value!r} must be an identifier other than 'inputs'")
        return value

    def sources(self) -> set[str]:
        """The steps (or 'inputs') this step reads from."""
        return {w.split(".", 1)[0] for w in self.inputs.values() if isinstance(w, str)}


class Wire(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    source: str  # "inputs.x" or "step.output"


class PipelineSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    namespace: str
    name: str
    version: str
    doc: str = ""
    method: str = "run"
    inputs: list[Parameter] = Field(default_factory=list)
    steps: list[Step]
    outputs: list[Wire]

    @property
    def qualified_name(self) -> str:
        return f"{self.namespace}/{self.name}"


def _wire_parts(wire: str, where: str) -> tuple[str, str]:
    source, sep, field = wire.partition(".")
    if not sep or not source or not field:
        raise ValidationError(f"{where}: wire {wire!r} must be 'inputs.<name>' or "
                              "'<step>.<output>'")
    return source, field


def step_order(spec: PipelineSpec) -> list[list[Step]]:
    """The steps in waves: each wave depends only on earlier ones, so a wave runs in
    parallel. Raises ValidationError on unknown sources and cycles."""
    by_name = {s.name: s for s in spec.steps}
    if len(by_name) != len(spec.steps):
        raise ValidationError(f"pipeline {spec.qualified_name}: step names must be unique")
    for step in spec.steps:
        unknown = step.sources() - set(by_name) - {PIPELINE_INPUTS}
        if unknown:
            raise ValidationError(f"step {step.name!r} reads from unknown step(s) "
                                  f"{sorted(unknown)}")
    waves, done = [], {PIPELINE_INPUTS}
    remaining = list(spec.steps)
    while remaining:
        wave = [s for s in remaining if s.sources() <= done]
        if not wave:
            raise ValidationError(f"pipeline {spec.qualified_name}: steps "
                                  f"{sorted(s.name for s in remaining)} form a cycle")
        waves.append(wave)
        done |= {s.name for s in wave}
        remaining = [s for s in remaining if s not in wave]
    return waves


def check_pipeline(spec: PipelineSpec, resolve: Callable[[ServiceRef], ServiceManifest]
                   ) -> tuple[dict[str, str], dict[str, str]]:
    """Type-check every wire. Returns each step's service pinned to the exact version its
    types were checked against, and the type of each pipeline output."""
    step_order(spec)
    declared = {p.name: p.type for p in spec.inputs}
    for param in spec.inputs:
        try:
            as_type_spec(param.type)
        except TypeError as exc:
            raise ValidationError(f"pipeline input {param.name!r}: {exc}") from None
    produced: dict[str, dict[str, str]] = {PIPELINE_INPUTS: declared}
    pinned = {}
    for step in spec.steps:
        manifest = resolve(ServiceRef.parse(step.service))
        method = manifest.method(step.method)
        if method is None:
            raise ValidationError(f"step {step.name!r}: {manifest.qualified_name}@"
                                  f"{manifest.version} has no method {step.method!r}; "
                                  f"methods: {[m.name for m in manifest.methods]}")
        _check_step(step, method, produced)
        produced[step.name] = {p.name: p.type for p in method.outputs}
        pinned[step.name] = f"{manifest.qualified_name}@{manifest.version}"
    output_types = {}
    for out in spec.outputs:
        source, field = _wire_parts(out.source, f"pipeline output {out.name!r}")
        if field not in produced.get(source, {}):
            raise ValidationError(f"pipeline output {out.name!r}: {out.source!r} does not "
                                  "exist")
        output_types[out.name] = produced[source][field]
    return pinned, output_types


def pipeline_manifest(spec: PipelineSpec,
                      resolve: Callable[[ServiceRef], ServiceManifest]) -> ServiceManifest:
    """The manifest under which a checked pipeline is called like any service: one method,
    and a pipeline runtime holding the spec with every step pinned to an exact version."""
    from ._manifest import Runtime, RuntimeKind

    pinned, output_types = check_pipeline(spec, resolve)
    steps = [step.model_copy(update={"service": pinned[step.name]}) for step in spec.steps]
    frozen = spec.model_copy(update={"steps": steps})
    return ServiceManifest(
        namespace=spec.namespace, name=spec.name, version=spec.version, doc=spec.doc,
        methods=[pipeline_method(spec, output_types)],
        data_resources=_resources(spec, resolve),
        runtime=Runtime(kind=RuntimeKind.PIPELINE, pipeline=frozen.model_dump(mode="json")))


def _resources(spec: PipelineSpec,
               resolve: Callable[[ServiceRef], ServiceManifest]) -> list[DataResourceManifest]:
    """The data resources of all steps: one mapping serves every step declaring a name."""
    found: dict[str, DataResourceManifest] = {}
    for step in spec.steps:
        for resource in resolve(ServiceRef.parse(step.service)).data_resources:
            other = found.setdefault(resource.name, resource)
            if other.writable != resource.writable:
                raise ValidationError(f"data resource {resource.name!r} is writable in one "
                                      "step and read-only in another")
    return list(found.values())


def _check_step(step: Step, method: MethodManifest,
                produced: dict[str, dict[str, str]]) -> None:
    wanted = {p.name: p.type for p in method.inputs}
    missing = sorted(set(wanted) - set(step.inputs))
    unknown = sorted(set(step.inputs) - set(wanted))
    if missing or unknown:
        raise ValidationError(f"step {step.name!r} ({step.service}.{step.method}): missing "
                              f"input(s) {missing}, unknown input(s) {unknown}")
    for name, wire in step.inputs.items():
        where = f"step {step.name!r} input {name!r} ({wanted[name]})"
        if isinstance(wire, Constant):
            parse_type_name(wanted[name]).from_wire(wire.const, where)
            continue
        source, field = _wire_parts(wire, where)
        have = produced.get(source, {}).get(field)
        if have is None:
            raise ValidationError(f"{where}: wire {wire!r} names nothing; "
                                  f"{source!r} provides {sorted(produced.get(source, {}))}")
        if have != wanted[name]:
            raise ValidationError(f"{where}: wire {wire!r} carries {have}, but "
                                  f"{step.service}.{step.method} expects {wanted[name]}")


def pipeline_method(spec: PipelineSpec,
                    output_types: dict[str, str]) -> MethodManifest:
    return MethodManifest(name=spec.method, doc=spec.doc, inputs=list(spec.inputs),
                          outputs=[Parameter(name=o.name, type=output_types[o.name])
                                   for o in spec.outputs])


class Pipeline:
    """Write a pipeline in Python::

        p = Pipeline("brass/filter_then_detect", "1.0.0")
        cloud = p.input("point_cloud", PointCloud)
        kept = p.step("filter", "brass/pointcloud_filter@1.0", "crop", point_cloud=cloud,
                      box_min=p.const([-1, -1, 0]), box_max=p.const([1, 1, 2]),
                      organized=p.const(True))
        found = p.step("detect", "brass/instance_recognition@1", "detect_objects",
                       point_cloud=kept["point_cloud"])
        p.output("poses", found["poses"])
        spec = p.spec()
    """

    def __init__(self, reference: str, version: str, doc: str = "", method: str = "run"):
        ref = ServiceRef.parse(reference)
        self._head = {"namespace": ref.namespace, "name": ref.name, "version": version,
                      "doc": doc, "method": method}
        self._inputs: list[Parameter] = []
        self._steps: list[Step] = []
        self._outputs: list[Wire] = []

    def input(self, name: str, type_: Any) -> str:
        self._inputs.append(Parameter(name=name, type=as_type_spec(type_).type_name))
        return f"{PIPELINE_INPUTS}.{name}"

    @staticmethod
    def const(value: Any) -> Constant:
        return Constant(const=value)

    def step(self, name: str, service: str, method: str, timeout_s: float | None = None,
             **inputs: str | Constant) -> dict[str, str]:
        self._steps.append(Step(name=name, service=service, method=method, inputs=inputs,
                                timeout_s=timeout_s))
        return _Outputs(name)

    def output(self, name: str, wire: str) -> None:
        self._outputs.append(Wire(name=name, source=wire))

    def spec(self) -> PipelineSpec:
        return PipelineSpec(**self._head, inputs=self._inputs, steps=self._steps,
                            outputs=self._outputs)


class _Outputs(dict):  # type: ignore[type-arg]
    """``step["output"]`` gives the wire ``"step.output"``."""

    def __init__(self, step: str) -> None:
        super().__init__()
        self.step = step

    def __missing__(self, key: str) -> str:
        return f"{self.step}.{key}"
