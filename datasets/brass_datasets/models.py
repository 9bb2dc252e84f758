"""Simulator models from an object's mesh folder (Section 5.3 of the source): URDF (ROS,
pybullet), SDFormat (Gazebo), OpenRAVE KinBody XML, and a signed distance field grid.

The output folder is self-contained::

    <out>/<name>.urdf  <name>.sdf  <name>.kinbody.xml  <name>.sdf_grid.npz
    <out>/meshes/textured.obj (+ .mtl, texture)   the visual mesh, copied
    <out>/meshes/collision.obj                    the welded solid the mass, inertia,
                                                  collisions and distances come from
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from .inertia import MassProperties, mass_properties
from .kinbody import kinbody_xml
from .meshes import VISUAL, MeshFolder, SolidMesh, load_solid, locate
from .object_model import ObjectModel
from .sdf_grid import compute_grid
from .sdformat import sdformat_xml
from .urdf import urdf_xml

MESHES = "meshes"
COLLISION = "collision.obj"


class ModelFormat(str, Enum):
    URDF = "urdf"
    SDFORMAT = "sdf"
    KINBODY = "kinbody"
    SDF_GRID = "sdf-grid"

    def filename(self, name: str) -> str:
        return {ModelFormat.URDF: f"{name}.urdf", ModelFormat.SDFORMAT: f"{name}.sdf",
                ModelFormat.KINBODY: f"{name}.kinbody.xml",
                ModelFormat.SDF_GRID: f"{name}.sdf_grid.npz"}[self]


@dataclass(frozen=True)
class ModelOptions:
    mass_kg: float
    name: str | None = None                 # default: the object's folder name
    formats: tuple[ModelFormat, ...] = tuple(ModelFormat)
    grid_resolution: int = 32


@dataclass
class ExportedModels:
    name: str
    folder: MeshFolder
    solid: SolidMesh
    mass: MassProperties
    files: dict[ModelFormat, Path] = field(default_factory=dict)


def _copy_meshes(folder: MeshFolder, solid: SolidMesh, out: Path) -> None:
    meshes = out / MESHES
    meshes.mkdir(parents=True, exist_ok=True)
    for source in folder.visual_files():
        shutil.copyfile(source, meshes / source.name)
    solid.mesh.export(meshes / COLLISION, file_type="obj", include_normals=False,
                      include_texture=False)


def export_models(mesh_folder: Path, out: Path, options: ModelOptions) -> ExportedModels:
    """Write the requested formats for the object in ``mesh_folder`` into ``out``."""
    folder = locate(mesh_folder)
    solid = load_solid(folder)
    name = options.name or folder.name
    mass = mass_properties(solid.mesh, options.mass_kg)
    model = ObjectModel(name, mass, f"{MESHES}/{VISUAL}", f"{MESHES}/{COLLISION}")
    out = Path(out)
    _copy_meshes(folder, solid, out)
    exported = ExportedModels(name, folder, solid, mass)
    writers = {ModelFormat.URDF: urdf_xml, ModelFormat.SDFORMAT: sdformat_xml,
               ModelFormat.KINBODY: kinbody_xml}
    for kind in options.formats:
        path = out / kind.filename(name)
        if kind is ModelFormat.SDF_GRID:
            compute_grid(solid.mesh, options.grid_resolution).save(path)
        else:
            path.write_text(writers[kind](model))
        exported.files[kind] = path
    return exported
