"""A signed distance field on a regular grid, computed from an object's watertight mesh, for
planners such as CHOMP that need one to avoid collisions (Section 5.3 of the source).

Convention (CHOMP's): distances in metres, negative inside the object, positive outside.
Value ``[i, j, k]`` is the distance at ``origin + spacing * (i, j, k)``. Distances are exact
point-to-triangle distances and signs come from ray parity voting (Open3D's CPU raycasting
scene), so they are right for any closed mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from .errors import MeshFolderError

GRID_FORMAT = "brass-sdf-grid/1"
SIGN_VOTES = 3   # rays per point: the majority decides inside, robust to grazing rays


@dataclass(frozen=True)
class SignedDistanceGrid:
    origin: np.ndarray      # (3,) float64, metres: the centre of cell [0, 0, 0]
    spacing: float          # metres between cell centres
    values: np.ndarray      # (nx, ny, nz) float32, metres, negative inside

    @property
    def shape(self) -> tuple[int, int, int]:
        nx, ny, nz = self.values.shape
        return (nx, ny, nz)

    def points(self) -> np.ndarray:
        """The (nx, ny, nz, 3) coordinates of the cell centres."""
        axes = [self.origin[i] + self.spacing * np.arange(n) for i, n in enumerate(self.shape)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def sample(self, points: np.ndarray) -> np.ndarray:
        """Trilinear interpolation at (N, 3) points inside the grid."""
        from scipy.ndimage import map_coordinates

        cells = (np.asarray(points, dtype=np.float64) - self.origin) / self.spacing
        return np.asarray(map_coordinates(self.values, cells.T, order=1, mode="nearest"))

    def save(self, path: Path) -> None:
        with open(path, "wb") as f:  # np.savez would append '.npz' to other names
            np.savez_compressed(f, format=np.array(GRID_FORMAT), origin=self.origin,
                                spacing=np.array(self.spacing), values=self.values)

    @classmethod
    def load(cls, path: Path) -> SignedDistanceGrid:
        with np.load(path) as data:
            if str(data.get("format", "")) != GRID_FORMAT:
                raise MeshFolderError(f"{path}: not a {GRID_FORMAT} file")
            return cls(data["origin"], float(data["spacing"]), data["values"])


def signed_distances(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) from (..., 3) ``points`` to the closed ``mesh``."""
    import open3d as o3d

    tensor: Any = o3d.core.Tensor  # its stubs list no overload for a numpy array
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(tensor(np.asarray(mesh.vertices, dtype=np.float32)),
                        tensor(np.asarray(mesh.faces, dtype=np.uint32)))
    query = tensor(np.ascontiguousarray(points, dtype=np.float32))
    return np.asarray(scene.compute_signed_distance(query, nsamples=SIGN_VOTES).numpy())


def compute_grid(mesh: trimesh.Trimesh, resolution: int = 32,
                 padding_cells: int = 3) -> SignedDistanceGrid:
    """A grid with ``resolution`` cells along the mesh's longest side, plus
    ``padding_cells`` on every side so that the field is positive all round."""
    if resolution < 2:
        raise MeshFolderError(f"grid resolution {resolution}: need at least 2 cells")
    low, high = (np.asarray(b, dtype=np.float64) for b in mesh.bounds)
    spacing = float((high - low).max()) / (resolution - 1)
    origin = low - padding_cells * spacing
    shape = np.ceil((high - low) / spacing).astype(int) + 1 + 2 * padding_cells
    grid = SignedDistanceGrid(origin, spacing, np.zeros(tuple(shape), dtype=np.float32))
    values = signed_distances(mesh, grid.points()).astype(np.float32)
    return SignedDistanceGrid(origin, spacing, values.reshape(grid.shape))
