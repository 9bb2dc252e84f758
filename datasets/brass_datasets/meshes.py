"""Object mesh folders on disk, and the solid mesh inside them (Section 5.3.1 of the source).

Three layouts are recognised:

- the YCB release's ``<object>/google_16k/`` (16k-vertex scan) and ``<object>/poisson/``
  (Poisson reconstruction): ``textured.obj`` (+ ``textured.mtl``), ``texture_map.png``,
  ``nontextured.ply``; the object folder or the mesh folder itself may be given, and
  ``google_16k`` is preferred when both exist;
- a plain folder with ``textured.obj``, ``textured.mtl`` and ``texture_map.jpg`` (the layout
  of the scans in ``shared/data/objects/``).

The *solid* is the mesh that mass properties, collision shapes and signed distances are
computed from: ``nontextured.ply`` when the folder has one, else ``textured.obj`` with its
vertices welded by position (a textured OBJ splits vertices along UV seams, which leaves it
open until they are merged).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from trimesh.grouping import group_rows

from .errors import MeshFolderError

VISUAL = "textured.obj"
SOLID = "nontextured.ply"
TEXTURE_NAMES = ("texture_map.png", "texture_map.jpg")


class MeshLayout(str, Enum):
    YCB_GOOGLE_16K = "google_16k"
    YCB_POISSON = "poisson"
    TEXTURED_OBJ = "textured_obj"


@dataclass(frozen=True)
class MeshFolder:
    """Where an object's meshes are; ``name`` is the object's label (its folder name)."""

    name: str
    layout: MeshLayout
    directory: Path                 # the folder holding textured.obj

    @property
    def visual(self) -> Path:
        return self.directory / VISUAL

    @property
    def solid_source(self) -> Path:
        ply = self.directory / SOLID
        return ply if ply.is_file() else self.visual

    def visual_files(self) -> list[Path]:
        """The textured OBJ with its materials and texture, to be copied together."""
        extra = sorted(self.directory.glob("*.mtl")) + [
            self.directory / t for t in TEXTURE_NAMES if (self.directory / t).is_file()]
        return [self.visual, *extra]


def locate(path: Path) -> MeshFolder:
    """The mesh folder at ``path`` (an object folder or a mesh folder)."""
    path = Path(path)
    if not path.is_dir():
        raise MeshFolderError(f"mesh folder {str(path)!r} does not exist or is not a folder")
    for layout in (MeshLayout.YCB_GOOGLE_16K, MeshLayout.YCB_POISSON):
        if (path / layout.value / VISUAL).is_file():
            return MeshFolder(path.resolve().name, layout, path / layout.value)
        if path.name == layout.value and (path / VISUAL).is_file():
            return MeshFolder(path.resolve().parent.name, layout, path)
    if (path / VISUAL).is_file():
        return MeshFolder(path.resolve().name, MeshLayout.TEXTURED_OBJ, path)
    found = sorted(p.name for p in path.iterdir())[:20]
    raise MeshFolderError(f"mesh folder {str(path)!r}: no {VISUAL} in it, nor in google_16k/ "
                          f"or poisson/ below it (it holds {found})")


@dataclass(frozen=True)
class SolidMesh:
    """The solid of an object, in metres, with how closed it is."""

    mesh: trimesh.Trimesh
    source: Path
    open_edges: int                 # edges with one face: 0 for a closed surface
    watertight: bool                # closed and every edge shared by exactly two faces


def load_solid(folder: MeshFolder) -> SolidMesh:
    """The welded solid; refused when it has holes or encloses no volume."""
    source = folder.solid_source
    try:
        loaded: Any = trimesh.load(source, force="mesh", process=False)
    except (ValueError, OSError) as exc:
        raise MeshFolderError(f"{source}: cannot read the mesh ({exc})") from None
    mesh = trimesh.Trimesh(np.asarray(loaded.vertices, dtype=np.float64),
                           np.asarray(loaded.faces), process=True)
    mesh.merge_vertices()
    if mesh.volume < 0:
        mesh.invert()  # faces wound inwards: the same solid
    open_edges = len(group_rows(mesh.edges_sorted, require_count=1))
    if open_edges:
        trimesh.repair.fill_holes(mesh)
        open_edges = len(group_rows(mesh.edges_sorted, require_count=1))
    if open_edges:
        raise MeshFolderError(f"{source}: the mesh has {open_edges} open edge(s) that hole "
                              "filling cannot close, so it has no inside; use the folder's "
                              "watertight Poisson mesh (poisson/nontextured.ply)")
    if not mesh.volume > 0:
        raise MeshFolderError(f"{source}: the mesh encloses no volume ({mesh.volume:g} m³)")
    return SolidMesh(mesh, source, open_edges, bool(mesh.is_watertight))
