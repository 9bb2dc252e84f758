"""Where the simulated rig's cameras are, drawn from a seed: five mounts on a quarter-circle
arc (NP1 low at the side, NP5 overhead), each a Canon with a Carmine on top (colour camera
and, 2.5 cm beside it, the IR/depth camera). Intrinsics and mounts are perturbed from their
nominal values so calibration has something to find; so is the depth-from-IR offset.

World frame: turntable centre at the origin, z up. The table frame turns with the turntable.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from brass_datasets.render import Intrinsics, look_at

from ..calibration_model import CameraCalibration, DepthCalibration, RigCalibration
from ..errors import ScanInputError
from ..timing import DeviceTimings

CANON_FULL = Intrinsics(4000.0, 4000.0, 2135.5, 1423.5, 4272, 2848)
CARMINE_RGB_FULL = Intrinsics(1050.0, 1050.0, 639.5, 511.5, 1280, 1024)
CARMINE_IR_FULL = Intrinsics(575.0, 575.0, 319.5, 239.5, 640, 480)
ELEVATIONS_DEG = (10.0, 30.0, 50.0, 70.0, 90.0)
ARC_RADIUS_M = 0.75
LOOK_AT_HEIGHT_M = 0.06


@dataclass(frozen=True)
class BoardSpec:
    """A chessboard: ``squares`` (rows, columns), square side in metres."""

    squares: tuple[int, int] = (7, 10)
    square_m: float = 0.025

    @property
    def inner(self) -> tuple[int, int]:
        return self.squares[0] - 1, self.squares[1] - 1

    @property
    def size_m(self) -> tuple[float, float]:
        """(width along columns, height along rows)."""
        return self.squares[1] * self.square_m, self.squares[0] * self.square_m

    def object_points(self) -> np.ndarray:
        """Inner corners in the board frame (row-major, x along columns, z into the board)."""
        rows, cols = self.inner
        j, i = np.meshgrid(np.arange(cols), np.arange(rows))
        return np.stack([j.ravel() * self.square_m, i.ravel() * self.square_m,
                         np.zeros(rows * cols)], 1)

    def plane_from_board(self) -> np.ndarray:
        """4x4: board frame -> the frame of ``TexturedMesh.plane`` (centred, facing +z,
        texture top row along +y, left column along -x)."""
        width, height = self.size_m
        H = np.diag([1.0, -1.0, -1.0, 1.0])
        H[0, 3] = -width / 2 + self.square_m
        H[1, 3] = height / 2 - self.square_m
        return H


@dataclass
class SimSettings:
    """Scale settings of a simulated scan (tests use few stops and small images)."""

    stops: int = 120
    canon_scale: float = 1.0
    carmine_rgb_scale: float = 1.0
    depth_scale: float = 1.0
    cameras: tuple[int, ...] = (1, 2, 3, 4, 5)  # which mounts exist; 5 must be present
    seed: int = 0
    timings: DeviceTimings = field(default_factory=DeviceTimings)
    board: BoardSpec = field(default_factory=BoardSpec)
    board_center_m: tuple[float, float] = (0.18, 0.0)   # on the table, beside the object
    depth_noise: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.stops, int) or self.stops < 1 or 360 % self.stops:
            raise ScanInputError(f"stops: expected a divisor of 360 (whole-degree steps), got "
                                 f"{self.stops!r}")
        for name in ("canon_scale", "carmine_rgb_scale", "depth_scale"):
            if not 0 < getattr(self, name) <= 1:
                raise ScanInputError(f"{name}: expected a factor in (0, 1], got "
                                     f"{getattr(self, name)}")
        if 5 not in self.cameras or not set(self.cameras) <= {1, 2, 3, 4, 5}:
            raise ScanInputError(f"cameras: expected mount numbers 1..5 including 5 (the "
                                 f"reference), got {self.cameras}")

    @property
    def step_deg(self) -> int:
        return 360 // self.stops


@dataclass
class CameraTruth:
    intrinsics: Intrinsics
    world_from_camera: np.ndarray


@dataclass
class RigTruth:
    """Ground truth of one simulated rig (never written into a scan's folder)."""

    cameras: dict[str, CameraTruth]         # N1.., NP1.. (colour), NP1_ir..
    depth_intrinsics: dict[str, Intrinsics]  # NP1.. (the depth image)
    depth_offset: tuple[float, float]
    board: BoardSpec
    table_from_board: np.ndarray

    def H_from_ref(self, name: str) -> np.ndarray:
        """4x4: reference (NP5 colour) frame -> camera ``name``."""
        ref = self.cameras["NP5"].world_from_camera
        return np.linalg.inv(self.cameras[name].world_from_camera) @ ref

    def to_json(self) -> dict[str, object]:
        return {"cameras": {n: {"intrinsics": asdict(c.intrinsics),
                                "world_from_camera": c.world_from_camera.tolist()}
                            for n, c in self.cameras.items()},
                "depth_intrinsics": {n: asdict(i) for n, i in self.depth_intrinsics.items()},
                "depth_offset": list(self.depth_offset),
                "table_from_board": self.table_from_board.tolist()}

    def save(self, path: Path) -> None:
        import json

        path.write_text(json.dumps(self.to_json(), indent=1))


def _perturbed(intrinsics: Intrinsics, rng: np.random.Generator, scale: float) -> Intrinsics:
    f = intrinsics.fx * (1 + rng.normal(0, 0.01))
    shifted = Intrinsics(f, f * (1 + rng.normal(0, 0.002)),
                         intrinsics.cx + rng.normal(0, 0.005) * intrinsics.width,
                         intrinsics.cy + rng.normal(0, 0.005) * intrinsics.height,
                         intrinsics.width, intrinsics.height)
    return shifted if scale == 1 else shifted.scaled(scale)


def _jitter(rng: np.random.Generator, degrees: float, metres: float) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3] = Rotation.from_rotvec(np.deg2rad(rng.normal(0, degrees, 3))).as_matrix()
    H[:3, 3] = rng.normal(0, metres, 3)
    return H


def _offset(dx: float, dy: float) -> np.ndarray:
    H = np.eye(4)
    H[:3, 3] = (dx, dy, 0.0)
    return H


def draw_truth(settings: SimSettings) -> RigTruth:
    """Cameras, intrinsics and the IR offset of one rig, drawn from ``settings.seed``."""
    rng = np.random.default_rng(settings.seed)
    cameras: dict[str, CameraTruth] = {}
    depth: dict[str, Intrinsics] = {}
    offset = (-4.8 + rng.normal(0, 0.15), -3.9 + rng.normal(0, 0.15))
    target = np.array([0.0, 0.0, LOOK_AT_HEIGHT_M])
    for n in settings.cameras:
        elevation = np.deg2rad(ELEVATIONS_DEG[n - 1])
        eye = target + ARC_RADIUS_M * np.array([-np.cos(elevation), 0.0, np.sin(elevation)])
        up = (1.0, 0.0, 0.0) if n == 5 else (0.0, 0.0, 1.0)
        canon = look_at(eye, target, up) @ _jitter(rng, 0.5, 0.003)
        # The Carmine sits on the Canon, 7 cm above it in the image's up direction.
        carmine = canon @ _offset(0.0, -0.07) @ _jitter(rng, 0.5, 0.002)
        ir = carmine @ _offset(-0.025, 0.0) @ _jitter(rng, 0.2, 0.0005)
        cameras[f"N{n}"] = CameraTruth(_perturbed(CANON_FULL, rng, settings.canon_scale), canon)
        cameras[f"NP{n}"] = CameraTruth(
            _perturbed(CARMINE_RGB_FULL, rng, settings.carmine_rgb_scale), carmine)
        ir_intr = _perturbed(CARMINE_IR_FULL, rng, settings.depth_scale)
        cameras[f"NP{n}_ir"] = CameraTruth(ir_intr, ir)
        s = settings.depth_scale
        depth[f"NP{n}"] = Intrinsics(ir_intr.fx, ir_intr.fy, ir_intr.cx + offset[0] * s,
                                     ir_intr.cy + offset[1] * s, ir_intr.width,
                                     ir_intr.height)
    return RigTruth(cameras, depth, offset, settings.board, table_from_plane(settings)
                    @ settings.board.plane_from_board())


def table_from_plane(settings: SimSettings) -> np.ndarray:
    """Where the board's plane lies on the table: its long side tangential."""
    H = np.eye(4)
    H[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    H[:2, 3] = settings.board_center_m
    return H


def truth_calibration(truth: RigTruth) -> RigCalibration:
    """The calibration a perfect calibrator would write (for tests of the model stages)."""
    cal = RigCalibration(reference="NP5")
    for name, cam in truth.cameras.items():
        if name.endswith("_ir"):
            continue
        i = cam.intrinsics
        cal.cameras[name] = CameraCalibration(i.K, np.zeros(5), truth.H_from_ref(name),
                                              i.width, i.height)
    for name, depth in truth.depth_intrinsics.items():
        ir = truth.cameras[f"{name}_ir"].intrinsics
        cal.depth[name] = DepthCalibration(ir.K, np.zeros(5), depth.K,
                                           truth.H_from_ref(f"{name}_ir"), 1.0, 0.0,
                                           depth.width, depth.height)
    return cal
