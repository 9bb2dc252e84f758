"""Brass: robotics algorithms as versioned cloud services.

Implementers subclass ``Service`` and declare methods with ``@input``/``@output``;
end-users call them with ``brass.connect('brass://ns/name', data_mapping={...})``.
"""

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
