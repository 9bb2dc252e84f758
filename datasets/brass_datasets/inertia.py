"""Mass properties of a rigid object: the table's mass spread uniformly through the solid
mesh (Section 5.3 of the source: the URDF "provides a way of specifying mass properties").

The inertia tensor is about the centre of mass, in the mesh's axes, as URDF's
``<inertial>``, SDFormat's ``<inertial>`` and OpenRAVE's ``<Mass type="custom">`` expect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from .errors import MeshFolderError


@dataclass(frozen=True)
class MassProperties:
    mass_kg: float
    center_of_mass: tuple[float, float, float]           # metres, in the mesh frame
    inertia: tuple[tuple[float, float, float], ...]      # 3×3, kg·m², about the COM
    volume_m3: float

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.array(self.inertia, dtype=np.float64)

    def urdf_terms(self) -> dict[str, float]:
        """``ixx ixy ixz iyy iyz izz`` (the tensor's upper triangle)."""
        i = self.inertia_matrix
        return {"ixx": i[0, 0], "ixy": i[0, 1], "ixz": i[0, 2], "iyy": i[1, 1],
                "iyz": i[1, 2], "izz": i[2, 2]}


def mass_properties(mesh: trimesh.Trimesh, mass_kg: float) -> MassProperties:
    """Uniform density ``mass / volume`` through ``mesh`` (a closed solid, in metres)."""
    if not mass_kg > 0:
        raise MeshFolderError(f"mass {mass_kg!r} kg: a rigid body needs a positive mass")
    volume = float(mesh.volume)
    if not volume > 0:
        raise MeshFolderError(f"the mesh encloses no volume ({volume:g} m³)")
    solid = mesh.copy()
    solid.density = mass_kg / volume
    inertia = np.asarray(solid.moment_inertia, dtype=np.float64)
    inertia = (inertia + inertia.T) / 2
    cx, cy, cz = (float(v) for v in solid.center_mass)
    rows = tuple((float(r[0]), float(r[1]), float(r[2])) for r in inertia)
    return MassProperties(mass_kg, (cx, cy, cz), rows, volume)
