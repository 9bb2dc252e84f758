"""The services and pipelines that ship with Brass and that ``brass up`` loads."""

from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass

from brass._manifest import ServiceManifest
from brass._pipeline import Pipeline, PipelineSpec, pipeline_manifest
from brass._references import ServiceRef, Version
from brass._service import build_manifest
from brass._types import Matrix, PointCloud, Pose

log = logging.getLogger("brass.registry")


@dataclass(frozen=True)
class BundledService:
    reference: str   # ns/name
    entry: str       # package.module:Class


BUNDLED = (
    BundledService("brass/pointcloud_filter", "brass_pointcloud_filter.service:PointCloudFilter"),
    BundledService("brass/grasp_outcomes", "brass_grasp_outcomes.service:GraspOutcomes"),
    BundledService("brass/cloth_disambiguation",
                   "brass_cloth_disambiguation.service:ClothDisambiguation"),
    BundledService("brass/cloth_reconfigure", "brass_cloth_reconfigure.service:ClothReconfigure"),
    BundledService("brass/instance_recognition",
                   "brass_recognition.service:InstanceRecognition"),
    BundledService("brass/scanner_control", "brass_scanner_control.service:ScannerControl"),
)


def bundled_manifests() -> list[ServiceManifest]:
    """Manifests of the bundled services whose packages are installed."""
    manifests = []
    for bundled in BUNDLED:
        module_name, _, class_name = bundled.entry.partition(":")
        try:
            cls = getattr(importlib.import_module(module_name), class_name)
        except ImportError as exc:
            log.warning("bundled service %s is not installed (%s); skipping", bundled.reference,
                        exc)
            continue
        namespace, name = bundled.reference.split("/")
        manifests.append(build_manifest(cls, namespace, name))
    return manifests


@dataclass(frozen=True)
class BundledPipeline:
    reference: str   # ns/name
    entry: str       # package.module:function returning the PipelineSpec


def filter_then_detect() -> PipelineSpec:
    """The source's pipeline example (chapter 6): the robot's own arm removed from the cloud
    by the self-occlusion filter, in organized mode so the image structure survives, and
    the rest handed to instance recognition, server-side."""
    p = Pipeline("brass/filter_then_detect", "1.0.0", doc=filter_then_detect.__doc__ or "")
    cloud = p.input("point_cloud", PointCloud)
    links = p.input("link_poses", Pose[...])
    sizes = p.input("link_sizes", Matrix)
    kept = p.step("filter", "brass/pointcloud_filter@1", "remove_robot", point_cloud=cloud,
                  link_poses=links, link_sizes=sizes, padding=p.const(0.02),
                  organized=p.const(True))
    found = p.step("detect", "brass/instance_recognition@1", "detect_objects",
                   point_cloud=kept["point_cloud"])
    p.output("poses", found["poses"])
    p.output("labels", found["labels"])
    return p.spec()


BUNDLED_PIPELINES = (
    BundledPipeline("brass/filter_then_detect", "brass_registry.bundled:filter_then_detect"),
)


def bundled_pipeline_manifests(services: list[ServiceManifest]) -> list[ServiceManifest]:
    """Manifests of the bundled pipelines whose steps are all among ``services`` (the
    bundled services that are installed), checked like any registered pipeline."""
    def resolve(ref: ServiceRef) -> ServiceManifest:
        found = [m for m in services if m.qualified_name == ref.qualified_name
                 and ref.matches(Version.parse(m.version))]
        if not found:
            raise LookupError(str(ref))
        return max(found, key=lambda m: Version.parse(m.version).as_tuple())

    manifests = []
    for bundled in BUNDLED_PIPELINES:
        module_name, _, function = bundled.entry.partition(":")
        try:
            spec = getattr(importlib.import_module(module_name), function)()
            manifests.append(pipeline_manifest(spec, resolve))
        except (ImportError, LookupError) as exc:
            log.warning("bundled pipeline %s is not available (%s); skipping",
                        bundled.reference, exc)
    return manifests
