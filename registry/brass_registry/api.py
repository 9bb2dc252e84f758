"""The control plane's HTTP API: load service versions, set replica counts, upload and
browse datasets. Mounted beside the gateway's routes by ``brass up``."""

from __future__ import annotations

import io
import tarfile
import tempfile
from pathlib import Path, PurePosixPath
from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from brass._exceptions import BadRequest, NotFound, ValidationError
from brass._manifest import ServiceManifest
from brass._references import DatasetRef, ServiceRef

from .catalog import ServiceCatalog
from .controller import ReplicaController
from .datasets import FilesystemDatasetStore
from .identity import Action, authorize

DATASET_UPLOAD_LIMIT = 8 * 1024 * 1024 * 1024


class LoadRequest(BaseModel):
    manifest: ServiceManifest
    replicas: int = Field(1, ge=0, le=64)


class ReplicasRequest(BaseModel):
    replicas: int = Field(ge=0, le=64)


def registry_router(controller: ReplicaController | None,
                    datasets: FilesystemDatasetStore) -> APIRouter:
    router = APIRouter(tags=["registry"])

    def gateway(request: Request) -> Any:
        return request.app.state.brass

    async def identity(request: Request, action: Action, resource: str) -> Any:
        return authorize(await gateway(request).identify(request.headers.get("authorization")),
                         action, resource)

    @router.put("/v1/services/{ns}/{name}/{version}", summary="Load a service version")
    async def load(ns: str, name: str, version: str, body: LoadRequest,
                   request: Request) -> dict[str, Any]:
        ref = ServiceRef.parse(f"{ns}/{name}@{version}")
        await identity(request, Action.LOAD, ref.qualified_name)
        manifest = body.manifest
        if (manifest.qualified_name, manifest.version) != (ref.qualified_name, ref.selector):
            raise ValidationError(f"the manifest describes {manifest.qualified_name}@"
                                  f"{manifest.version}, not {ref}")
        created = await ServiceCatalog(gateway(request).redis).load(manifest)
        gateway(request).catalog.invalidate(manifest.qualified_name)
        if controller is not None:
            controller.set_desired(manifest, body.replicas)
        return {"service": str(manifest.ref), "created": created, "replicas": body.replicas}

    # PUT, not POST: POST on this path is a call of a method named 'replicas'.
    @router.put("/v1/services/{ns}/{name}/{version}/replicas",
                 summary="Set the number of replicas of a version")
    async def set_replicas(ns: str, name: str, version: str, body: ReplicasRequest,
                           request: Request) -> dict[str, Any]:
        ref = ServiceRef.parse(f"{ns}/{name}@{version}")
        await identity(request, Action.LOAD, ref.qualified_name)
        manifest = await gateway(request).catalog.resolve(ref)
        if controller is None:
            raise BadRequest("this registry runs no replicas (no runtime is configured)")
        controller.set_desired(manifest, body.replicas)
        return {"service": str(manifest.ref), "replicas": body.replicas}

    @router.get("/v1/replicas", summary="Desired replicas per service version")
    async def replicas(request: Request) -> dict[str, Any]:
        await identity(request, Action.CALL, "replicas")
        return {"desired": controller.desired() if controller else {}}

    @router.get("/v1/datasets", summary="List datasets")
    async def list_datasets(request: Request) -> dict[str, Any]:
        await identity(request, Action.DATASET_READ, "datasets")
        return {"datasets": [{"dataset": d, "versions": datasets.versions(d)}
                             for d in datasets.list_datasets()]}

    @router.get("/v1/datasets/{ns}/{name}/{version}", summary="Files of a dataset version")
    async def dataset_version(ns: str, name: str, version: str,
                              request: Request) -> dict[str, Any]:
        ref = DatasetRef.parse(f"{ns}/{name}@{version}")
        await identity(request, Action.DATASET_READ, str(ref))
        found = datasets.resolve(ref)
        return {"dataset": found.qualified_name, "version": found.version,
                "files": {p: vars(e) for p, e in found.files.items()}}

    @router.put("/v1/datasets/{ns}/{name}", summary="Upload a tar of files as a new version")
    async def push(ns: str, name: str, request: Request) -> dict[str, Any]:
        ref = DatasetRef.parse(f"{ns}/{name}")
        await identity(request, Action.DATASET_WRITE, str(ref))
        body = bytearray()
        async for chunk in request.stream():
            body += chunk
            if len(body) > DATASET_UPLOAD_LIMIT:
                raise BadRequest("dataset upload over 8 GiB: push it in parts")
        with tempfile.TemporaryDirectory() as tmp:
            _untar(bytes(body), Path(tmp))
            version = datasets.push_directory(Path(tmp), ref.qualified_name,
                                              message=request.headers.get("x-brass-message", ""))
        return {"dataset": version.qualified_name, "version": version.version,
                "files": len(version.files)}

    return router


def _untar(data: bytes, target: Path) -> None:
    """Extract regular files and directories only, refusing paths that leave ``target``."""
    try:
        archive = tarfile.open(fileobj=io.BytesIO(data), mode="r:*")  # noqa: SIM115
    except tarfile.TarError as exc:
        raise BadRequest(f"dataset upload: not a tar archive ({exc})") from None
    with archive:
        for member in archive.getmembers():
            path = PurePosixPath(member.name)
            if path.is_absolute() or ".." in path.parts:
                raise ValidationError(f"dataset upload: path {member.name!r} leaves the "
                                      "dataset root")
            if not (member.isfile() or member.isdir()):
                raise ValidationError(f"dataset upload: {member.name!r} is a link or device;"
                                      " only files and folders may be uploaded")
        archive.extractall(target, filter="data")
    if not any(target.iterdir()):
        raise NotFound("dataset upload: the archive holds no files")
