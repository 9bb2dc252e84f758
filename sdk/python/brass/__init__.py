"""Brass: robotics algorithms as versioned cloud services.

Implementers subclass ``Service`` and declare methods with ``@input``/``@output``;
end-users call them with ``brass.connect('brass://ns/name', data_mapping={...})``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ._client import CallResult, Client, Job, ServiceProxy, connect
    from ._codec import Encoding, decode, encode
    from ._exceptions import (
                              BadRequest,
                              BrassError,
                              Cancelled,
                              Conflict,
                              DeadlineExceeded,
                              DeclarationError,
                              Forbidden,
                              InternalError,
                              NotFound,
                              PayloadTooLarge,
                              RateLimited,
                              ServiceUnavailable,
                              StatelessnessError,
                              Unauthorized,
                              ValidationError,
    )
    from ._manifest import ServiceManifest
    from ._pipeline import Pipeline, PipelineSpec
    from ._references import DatasetRef, ServiceRef, Version
    from ._resources import DataResource, WritableResource
    from ._service import Service, build_manifest, data_resource, input, output, startup
    from ._types import (
                              ArrayOf,
                              Bool,
                              Bytes,
                              CameraIntrinsics,
                              DepthImage,
                              Float,
                              Image,
                              Int,
                              Json,
                              Matrix,
                              Mesh,
                              PointCloud,
                              Pose,
                              String,
                              Transform,
                              Vector,
    )

# Where each public name lives. They are imported on first use (PEP 562), so that a process
# needing one corner of the SDK (the dataset transfer process, a CLI command) does not pay
# for all of it: the whole SDK takes about 0.3 s to import.
_WHERE: dict[str, str] = {
    "CallResult": "._client",
    "Client": "._client",
    "Job": "._client",
    "ServiceProxy": "._client",
    "connect": "._client",
    "Encoding": "._codec",
    "decode": "._codec",
    "encode": "._codec",
    "BadRequest": "._exceptions",
    "BrassError": "._exceptions",
    "Cancelled": "._exceptions",
    "Conflict": "._exceptions",
    "DeadlineExceeded": "._exceptions",
    "DeclarationError": "._exceptions",
    "Forbidden": "._exceptions",
    "InternalError": "._exceptions",
    "NotFound": "._exceptions",
    "PayloadTooLarge": "._exceptions",
    "RateLimited": "._exceptions",
    "ServiceUnavailable": "._exceptions",
    "StatelessnessError": "._exceptions",
    "Unauthorized": "._exceptions",
    "ValidationError": "._exceptions",
    "ServiceManifest": "._manifest",
    "Pipeline": "._pipeline",
    "PipelineSpec": "._pipeline",
    "DatasetRef": "._references",
    "ServiceRef": "._references",
    "Version": "._references",
    "DataResource": "._resources",
    "WritableResource": "._resources",
    "Service": "._service",
    "build_manifest": "._service",
    "data_resource": "._service",
    "input": "._service",
    "output": "._service",
    "startup": "._service",
    "ArrayOf": "._types",
    "Bool": "._types",
    "Bytes": "._types",
    "CameraIntrinsics": "._types",
    "DepthImage": "._types",
    "Float": "._types",
    "Image": "._types",
    "Int": "._types",
    "Json": "._types",
    "Matrix": "._types",
    "Mesh": "._types",
    "PointCloud": "._types",
    "Pose": "._types",
    "String": "._types",
    "Transform": "._types",
    "Vector": "._types",
}

__version__ = "0.1.0"

__all__ = [
    "ArrayOf",
    "BadRequest",
    "Bool",
    "BrassError",
    "Bytes",
    "CallResult",
    "CameraIntrinsics",
    "Cancelled",
    "Client",
    "Conflict",
    "DataResource",
    "DatasetRef",
    "DeadlineExceeded",
    "DeclarationError",
    "DepthImage",
    "Encoding",
    "Float",
    "Forbidden",
    "Image",
    "Int",
    "InternalError",
    "Job",
    "Json",
    "Matrix",
    "Mesh",
    "NotFound",
    "PayloadTooLarge",
    "Pipeline",
    "PipelineSpec",
    "PointCloud",
    "Pose",
    "RateLimited",
    "Service",
    "ServiceManifest",
    "ServiceProxy",
    "ServiceRef",
    "ServiceUnavailable",
    "StatelessnessError",
    "String",
    "Transform",
    "Unauthorized",
    "ValidationError",
    "Vector",
    "Version",
    "WritableResource",
    "build_manifest",
    "connect",
    "data_resource",
    "decode",
    "encode",
    "input",
    "output",
    "startup",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'brass' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
