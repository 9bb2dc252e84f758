"""The services that ship with Brass and that ``brass up`` loads."""

from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass

from brass._manifest import ServiceManifest
from brass._service import build_manifest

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
