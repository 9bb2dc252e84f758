"""A simulated robot for rerunning the source's experiments without hardware (section 3.3).

It holds an article with the XPBD cloth model of ``xpbd`` (not the HMM's convex simulator),
runs the disambiguation protocol of section 3.2.2 — measure the height, grasp the lowest
point with the free gripper, release the other — with the imperfections the source reports:
height noise, a lowest point chosen among near-lowest points, grasp slip of a few cm,
occasional fold-overs held by friction (Figure 3.9), and a camera whose segmented silhouette
is noisy. It also lays the cloth on the table, sees its contour and regrasps (section
3.2.4), failing when a grasp point is out of its reach (Table 3.2's main failure).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .contour import fill_triangles
from .mesh import ClothMesh, edges_of
from .xpbd import XpbdCloth


@dataclass(frozen=True)
class RobotNoise:
    height_sd: float = 0.01          # m
    lowest_slack: float = 0.015      # m: any vertex this close to the lowest may be taken
    slip: float = 0.03               # m: the gripper closes on a vertex this close (in space
                                     # and within 1.5× along the cloth)
    fold_probability: float = 0.08
    segmentation_px: int = 1


@dataclass(frozen=True)
class Camera:
    """A pinhole camera 1.5 m in front of the gripper plane, looking at it."""

    distance: float = 1.5
    focal: float = 525.0
    width: int = 640
    height: int = 480
    center_height: float = -0.45     # m, the plane point at the image centre


@dataclass(frozen=True)
class Reach:
    """Table points the arms reach: within ``radius`` of ``shoulder`` (gripper-plane
    coordinates, u across, v up before the cloth is laid down)."""

    shoulder: tuple[float, float] = (0.0, 0.15)
    radius: float = 0.95


@dataclass
class DisambiguationRun:
    heights: list[float]
    contour: np.ndarray
    held: tuple[int, int]              # true (left, right) vertices at the end
    positions: np.ndarray
    separation: float
    folded: bool
    history: list[int] = field(default_factory=list)   # vertices held, in order


class SimulatedRobot:
    def __init__(self, mesh: ClothMesh, rng: np.random.Generator,
                 noise: RobotNoise | None = None, camera: Camera | None = None,
                 reach: Reach | None = None, separation_ratio: float = 0.9) -> None:
        self.mesh = mesh
        self.cloth = XpbdCloth(mesh)
        self.rng = rng
        self.noise = noise or RobotNoise()
        self.camera = camera or Camera()
        self.reach = reach or Reach()
        self.separation_ratio = separation_ratio
        # Distances along the cloth (edge paths): a slipping gripper stays on the cloth's
        # surface, it does not jump to the other layer lying under the same spot.
        edges = edges_of(mesh.faces)
        lengths = np.linalg.norm(mesh.vertices[edges[:, 0]] - mesh.vertices[edges[:, 1]], axis=1)
        n = mesh.n_vertices
        self._surface = np.asarray(dijkstra(coo_matrix((lengths, (edges[:, 0], edges[:, 1])),
                                                       shape=(n, n)), directed=False))

    # ------------------------------------------------------------- disambiguation phase

    def disambiguation_run(self, transfers: int = 2) -> DisambiguationRun:
        """Pick the article up at a random vertex with the left gripper, do ``transfers``
        lowest-point regrasps, grasp the lowest point with the free gripper and look."""
        rest = self.mesh.vertices + self.rng.normal(0, 1e-3, self.mesh.vertices.shape)
        held = int(self.rng.integers(self.mesh.n_vertices))
        x = self.cloth.settle(rest - rest[held], {held: np.zeros(3)}, 2.5)
        heights, history = [], [held]
        for step in range(transfers + 1):
            heights.append(float(-x[:, 2].min() + self.rng.normal(0, self.noise.height_sd)))
            lowest = self._grasp_near(x, self._lowest(x))
            if step < transfers:
                held = lowest
                history.append(held)
                x = self.cloth.settle(x - x[held], {held: np.zeros(3)}, 2.0)
        separation = self.separation_ratio * heights[-1]
        left_is_holder = transfers % 2 == 0
        left, right = (held, lowest) if left_is_holder else (lowest, held)
        history.append(lowest)
        pinned = {left: np.array([0.0, separation / 2, 0.0]),
                  right: np.array([0.0, -separation / 2, 0.0])}
        start = x - x[held] + pinned[held]
        folded = bool(self.rng.random() < self.noise.fold_probability)
        sticks = self._fold(start) if folded else None
        x = self.cloth.settle(start, pinned, 3.0, sticks)
        return DisambiguationRun(heights, self.observe_contour(x), (left, right), x,
                                 separation, folded, history)

    def _lowest(self, x: np.ndarray) -> int:
        z = x[:, 2]
        candidates = np.flatnonzero(z <= z.min() + self.noise.lowest_slack)
        return int(self.rng.choice(candidates))

    def _grasp_near(self, x: np.ndarray, vertex: int) -> int:
        """Grasp slip: the gripper closes on a vertex up to ``slip`` from the intended one,
        in space and along the cloth."""
        near = np.flatnonzero((np.linalg.norm(x - x[vertex], axis=1) <= self.noise.slip)
                              & (self._surface[vertex] <= 1.5 * self.noise.slip))
        return int(self.rng.choice(near)) if len(near) else vertex

    def _fold(self, x: np.ndarray) -> list[tuple[int, int]]:
        """A lower flap caught on the cloth above it: one vertex of the lowest quarter stuck
        to a vertex 15–35 cm above it."""
        z = x[:, 2]
        low = np.flatnonzero(z <= np.quantile(z, 0.25))
        a = int(self.rng.choice(low))
        rise = z - z[a]
        above = np.flatnonzero((rise > 0.15) & (rise < 0.35)
                               & (np.abs(x[:, 1] - x[a, 1]) < 0.2))
        return [(a, int(self.rng.choice(above)))] if len(above) else []

    # ------------------------------------------------------------- camera

    def observe_contour(self, x: np.ndarray) -> np.ndarray:
        """The segmented silhouette's outer contour, back-projected onto the gripper plane
        (u = y, v = z, metres)."""
        cam = self.camera
        depth = x[:, 0] + cam.distance
        col = cam.width / 2 + cam.focal * x[:, 1] / depth
        row = cam.height / 2 - cam.focal * (x[:, 2] - cam.center_height) / depth
        shift = 4
        pixels = np.round(np.column_stack([col, row]) * (1 << shift)).astype(np.int32)
        mask = np.zeros((cam.height, cam.width), dtype=np.uint8)
        fill_triangles(mask, pixels[self.mesh.faces], shift)
        mask = self._segmentation_noise(mask)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        outline = max(contours, key=cv2.contourArea)[:, 0, :].astype(float)
        u = (outline[:, 0] - cam.width / 2) * cam.distance / cam.focal
        v = -(outline[:, 1] - cam.height / 2) * cam.distance / cam.focal + cam.center_height
        return np.column_stack([u, v])

    def _segmentation_noise(self, mask: np.ndarray) -> np.ndarray:
        k = self.noise.segmentation_px
        if k <= 0:
            return mask
        field_ = cv2.GaussianBlur(self.rng.normal(0, 1, mask.shape).astype(np.float32),
                                  (0, 0), 3.0)
        blurred = cv2.GaussianBlur(mask.astype(np.float32) / 255, (0, 0), float(k))
        return np.asarray(((blurred + 0.35 * field_ / field_.std() * 0.3) > 0.5)
                          .astype(np.uint8) * 255)

    # ------------------------------------------------------------- reconfiguration phase

    def _edge_vertex(self, x: np.ndarray, point_uv: np.ndarray) -> int:
        """The vertex a gripper sliding under the cloth's edge at a contour point closes on:
        the nearest rim vertex when one is within 3 cm, else the nearest vertex."""
        distance = np.linalg.norm(x[:, 1:3] - point_uv, axis=1)
        rim = np.flatnonzero(self.mesh.rim)
        nearest_rim = int(rim[np.argmin(distance[rim])])
        return nearest_rim if distance[nearest_rim] <= 0.03 else int(np.argmin(distance))

    def reachable(self, point_uv: np.ndarray) -> bool:
        return bool(np.linalg.norm(np.asarray(point_uv) - np.array(self.reach.shoulder))
                    <= self.reach.radius)

    def regrasp(self, x: np.ndarray, points_uv: np.ndarray,
                separation: float) -> tuple[tuple[int, int], np.ndarray] | None:
        """Lay the cloth down as it hangs (its configuration preserved, section 3.2.4), grasp
        the cloth at two table points and hold it up by them ``separation`` apart; None
        when a point is out of reach."""
        if not all(self.reachable(p) for p in points_uv):
            return None
        left = self._grasp_near(x, self._edge_vertex(x, points_uv[0]))
        right = self._grasp_near(x, self._edge_vertex(x, points_uv[1]))
        if left == right:
            return None
        pinned = {left: np.array([0.0, separation / 2, 0.0]),
                  right: np.array([0.0, -separation / 2, 0.0])}
        start = x - x[left] + pinned[left]
        return (left, right), self.cloth.settle(start, pinned, 3.0)
