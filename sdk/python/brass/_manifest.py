"""The service manifest (contract 2 of DESIGN.md): what a service version offers.

The same JSON sits in Redis (the registry) and in Docker image labels. Inputs and outputs
keep the order they are written in the source, top to bottom.
"""

from __future__ import annotations

from enum import Enum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ._exceptions import BadRequest
from ._references import ServiceRef, Version

MANIFEST_SCHEMA = 1


class RuntimeKind(str, Enum):
    PROCESS = "process"
    DOCKER = "docker"
    PIPELINE = "pipeline"  # run by the gateway: steps that call other services


class ResourceType(str, Enum):
    BINARY = "binary"


class Parameter(BaseModel):
    """One named, typed input or output of a method."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    type: str
    doc: str = ""


class MethodManifest(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    doc: str = ""
    inputs: list[Parameter] = Field(default_factory=list)
    outputs: list[Parameter] = Field(default_factory=list)

    def signature(self) -> str:
        """``detect_objects(point_cloud: PointCloud) -> (poses: Pose[...], labels: ...)``."""
        args = ", ".join(f"{p.name}: {p.type}" for p in self.inputs)
        outs = ", ".join(f"{p.name}: {p.type}" for p in self.outputs)
        return f"{self.name}({args}) -> ({outs})"


class DataResourceManifest(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    name: str
    type: ResourceType = ResourceType.BINARY
    writable: bool = False
    doc: str = ""


class Runtime(BaseModel):
    """How replicas start: a local process importing ``entry`` (``pkg.mod:Class``), or a
    Docker container of ``image``."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    kind: RuntimeKind = RuntimeKind.PROCESS
    entry: str | None = None
    image: str | None = None
    path: str | None = None  # process runtime: a directory to put on the worker's PYTHONPATH
    pipeline: dict[str, Any] | None = None  # pipeline runtime: the checked PipelineSpec
    # Replicas may open network connections of their own; by default they reach only the
    # broker, the gateway and the object store (Service class attribute ``network = True``).
    network: bool = False

    @model_validator(mode="after")
    def _one_target(self) -> Runtime:
        if self.kind is RuntimeKind.PROCESS and not self.entry:
            raise ValueError("a process runtime needs entry 'package.module:Class'")
        if self.kind is RuntimeKind.DOCKER and not self.image:
            raise ValueError("a docker runtime needs an image tag")
        if self.kind is RuntimeKind.PIPELINE and not self.pipeline:
            raise ValueError("a pipeline runtime needs its pipeline spec")
        return self


class ServiceManifest(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")
    schema_version: int = MANIFEST_SCHEMA
    namespace: str
    name: str
    version: str
    doc: str = ""
    methods: list[MethodManifest]
    data_resources: list[DataResourceManifest] = Field(default_factory=list)
    runtime: Runtime

    @field_validator("version")
    @classmethod
    def _semver(cls, value: str) -> str:
        try:
            return str(Version.parse(value))
        except BadRequest as exc:  # pydantic reports ValueErrors as validation errors
            raise ValueError(exc.message) from None

    @model_validator(mode="after")
    def _reference(self) -> ServiceManifest:
        try:
            ServiceRef.parse(f"{self.namespace}/{self.name}@{self.version}")
        except BadRequest as exc:
            raise ValueError(exc.message) from None
        return self

    @property
    def qualified_name(self) -> str:
        return f"{self.namespace}/{self.name}"

    @property
    def ref(self) -> ServiceRef:
        return ServiceRef(self.namespace, self.name, self.version)

    def method(self, name: str) -> MethodManifest | None:
        return next((m for m in self.methods if m.name == name), None)

    def resource(self, name: str) -> DataResourceManifest | None:
        return next((r for r in self.data_resources if r.name == name), None)

    def to_json(self) -> str:
        return self.model_dump_json()

    @classmethod
    def from_json(cls, text: str | bytes) -> ServiceManifest:
        return cls.model_validate_json(text)

    def public_view(self) -> dict[str, Any]:
        """What end-users see: the API, not where the code lives."""
        return self.model_dump(mode="json", exclude={"runtime"})
