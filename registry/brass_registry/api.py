"""The control plane's HTTP API: load service versions, set replica counts, and make a
service private to its namespace's owners (the dataset routes are ``dataset_api``). Mounted
beside the gateway's routes by ``brass up``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from brass import _keys
from brass._exceptions import BadRequest, ValidationError
from brass._manifest import RuntimeKind, ServiceManifest
from brass._pipeline import PipelineSpec, pipeline_manifest
from brass._references import ServiceRef

from .catalog import ServiceCatalog
from .controller import ReplicaController
from .dataset_access import NamespaceOwners
from .identity import Action, authorize


class LoadRequest(BaseModel):
    manifest: ServiceManifest
    replicas: int = Field(1, ge=0, le=64)
    public: bool | None = Field(None, description="false: only the namespace's owners (and "
                                "admins) see the service; omitted: unchanged (new: public)")


class ServiceSettings(BaseModel):
    public: bool = Field(description="false: invisible (404) to all but the namespace's "
                         "owners and admins")


class ReplicasRequest(BaseModel):
    replicas: int = Field(ge=0, le=64)


def registry_router(controller: ReplicaController | None) -> APIRouter:
    router = APIRouter(tags=["registry"])

    def gateway(request: Request) -> Any:
        return request.app.state.brass

    async def identity(request: Request, action: Action, resource: str) -> Any:
        return authorize(await gateway(request).identify(request.headers.get("authorization")),
                         action, resource)

    async def owner(request: Request, ref: ServiceRef) -> Any:
        """Only a namespace's owners (and admins) load into it; the first identity to load
        into a namespace nobody owns yet becomes its owner."""
        who = await identity(request, Action.LOAD, ref.qualified_name)
        if who.is_admin:
            return who
        owners = await NamespaceOwners(gateway(request).redis).claim(ref.namespace, who.name)
        return authorize(who, Action.LOAD, ref.qualified_name,
                         lambda checked, _ns: checked.name in owners)

    @router.put("/v1/services/{ns}/{name}/{version}", summary="Load a service version")
    async def load(ns: str, name: str, version: str, body: LoadRequest,
                   request: Request) -> dict[str, Any]:
        ref = ServiceRef.parse(f"{ns}/{name}@{version}")
        await owner(request, ref)
        manifest = body.manifest
        if (manifest.qualified_name, manifest.version) != (ref.qualified_name, ref.selector):
            raise ValidationError(f"the manifest describes {manifest.qualified_name}@"
                                  f"{manifest.version}, not {ref}")
        catalog = ServiceCatalog(gateway(request).redis)
        if body.public is not None:  # before the version exists: never visible by accident
            await catalog.set_private(manifest.qualified_name, not body.public)
        created = await catalog.load(manifest)
        gateway(request).catalog.invalidate(manifest.qualified_name)
        await _set_desired(gateway(request).redis, controller, manifest, body.replicas)
        return {"service": str(manifest.ref), "created": created, "replicas": body.replicas}

    # PUT, not POST: POST on this path is a call of a method named 'replicas'.
    @router.put("/v1/services/{ns}/{name}/{version}/replicas",
                 summary="Set the number of replicas of a version")
    async def set_replicas(ns: str, name: str, version: str, body: ReplicasRequest,
                           request: Request) -> dict[str, Any]:
        ref = ServiceRef.parse(f"{ns}/{name}@{version}")
        who = await owner(request, ref)
        manifest = await gateway(request).catalog.resolve(ref, who)
        if manifest.runtime.kind is RuntimeKind.PIPELINE:
            raise BadRequest(f"{manifest.qualified_name} is a pipeline: it has no replicas")
        await _set_desired(gateway(request).redis, controller, manifest, body.replicas)
        return {"service": str(manifest.ref), "replicas": body.replicas}

    @router.put("/v1/pipelines/{ns}/{name}/{version}",
                summary="Register a pipeline, called like a service afterwards")
    async def load_pipeline(ns: str, name: str, version: str, spec: PipelineSpec,
                            request: Request) -> dict[str, Any]:
        ref = ServiceRef.parse(f"{ns}/{name}@{version}")
        who = await owner(request, ref)
        if (spec.qualified_name, spec.version) != (ref.qualified_name, ref.selector):
            raise ValidationError(f"the spec describes {spec.qualified_name}@{spec.version}, "
                                  f"not {ref}")
        catalog = gateway(request).catalog
        refs = {ServiceRef.parse(step.service) for step in spec.steps}
        # A step naming a service the loader may not see is a 404, as for an unknown one.
        manifests = {r: await catalog.resolve(r, who) for r in refs}
        manifest = pipeline_manifest(spec, manifests.__getitem__)
        created = await ServiceCatalog(gateway(request).redis).load(manifest)
        catalog.invalidate(manifest.qualified_name)
        return {"service": str(manifest.ref), "created": created,
                "steps": {s["name"]: s["service"]
                          for s in manifest.runtime.pipeline["steps"]}}  # type: ignore[index]

    @router.patch("/v1/services/{ns}/{name}",
                  summary="Change a service's settings (public or private to its owners)")
    async def settings(ns: str, name: str, body: ServiceSettings,
                       request: Request) -> dict[str, Any]:
        ref = ServiceRef.parse(f"{ns}/{name}")
        # Not required to exist: a pipeline can be made private before it is registered.
        await owner(request, ref)
        await ServiceCatalog(gateway(request).redis).set_private(ref.qualified_name,
                                                                 not body.public)
        gateway(request).catalog.invalidate(ref.qualified_name)
        return {"service": ref.qualified_name, "public": body.public}

    @router.get("/v1/replicas", summary="Desired replicas per service version")
    async def replicas(request: Request) -> dict[str, Any]:
        who = await identity(request, Action.CALL, "replicas")
        catalog = gateway(request).catalog
        raw = await gateway(request).redis.hgetall(_keys.DESIRED_REPLICAS)
        return {"desired": {k.decode(): int(v) for k, v in raw.items()
                            if await catalog.visible(who, k.decode().partition("@")[0])}}

    return router


async def _set_desired(redis: Any, controller: ReplicaController | None,
                       manifest: ServiceManifest, count: int) -> None:
    """Record the replica count in Redis, where the controller of the platform reads it;
    when that controller runs in this process, it starts the replicas now."""
    if controller is not None:
        controller.set_desired(manifest, count)
    else:
        await redis.hset(_keys.DESIRED_REPLICAS, f"{manifest.qualified_name}@"
                         f"{manifest.version}", count)
