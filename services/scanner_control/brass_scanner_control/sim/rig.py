"""The simulated devices: each renders its view of the turntable scene with the shared CPU
ray caster and then spends its Table 4.1 latency on the virtual clock.

The scene is built once in the *table* frame; turning the turntable moves the cameras and the
light the other way, so nothing is rebuilt per stop. Carmines see structured-light depth
noise (``kinect_depth_noise``), and a depth frame taken while another Carmine's emitter is on
is degraded the way interfering IR patterns degrade it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from brass_datasets.render import (
    Intrinsics,
    Lighting,
    Render,
    Scene,
    TexturedMesh,
    kinect_depth_noise,
)

from ..clock import VirtualClock
from ..devices import Lights, RGBCamera, RGBDCamera, Rig, Turntable
from ..errors import DeviceError, ScanInputError
from ..formats import depth_to_units
from ..timing import DeviceTimings
from .geometry import BoardSpec, CameraTruth, RigTruth, SimSettings, draw_truth, table_from_plane

LIGHT_DIRECTION = (0.4, 0.2, -1.0)  # travelling down and away from the camera arc
OBJECT_ID, BOARD_ID = 1, 2
# The calibration target: larger than the turntable board, so it fills more of each view.
CALIBRATION_BOARD = BoardSpec((8, 11), 0.03)


def board_texture(board: BoardSpec, pixels_per_square: int = 24) -> np.ndarray:
    """The board's squares inside a one-square light margin (the detector needs it)."""
    rows, cols = board.squares
    inner = TexturedMesh.chessboard((rows, cols), pixels_per_square)
    light = inner[0, pixels_per_square]  # the first light square's colour
    p = pixels_per_square
    out = np.empty(((rows + 2) * p, (cols + 2) * p, 3), np.uint8)
    out[:] = light
    out[p:-p, p:-p] = inner
    return out


def board_mesh(board: BoardSpec) -> TexturedMesh:
    width, height = board.size_m
    return TexturedMesh.plane(width + 2 * board.square_m, height + 2 * board.square_m,
                              board_texture(board))


def on_table(mesh: TexturedMesh) -> np.ndarray:
    """4x4 placing ``mesh`` centred on the turntable, resting on it."""
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    H = np.eye(4)
    H[:3, 3] = (-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2])
    return H


@dataclass
class World:
    """What the devices look at: the scene in the table frame and the rig's shared state."""

    scene: Scene
    settings: SimSettings
    truth: RigTruth
    angle_deg: float = 0.0
    lights_on: bool = True

    def __post_init__(self) -> None:
        self.emitters: dict[str, bool] = {}
        self.interference_frames = 0
        self._lock = threading.Lock()
        # Build the ray caster now, not in the first (concurrent) device thread.
        self.scene.render(Intrinsics(1, 1, 0, 0, 1, 1), np.eye(4))

    def table_from_world(self) -> np.ndarray:
        H = np.eye(4)
        H[:3, :3] = Rotation.from_euler("z", -self.angle_deg, degrees=True).as_matrix()
        return H

    def render(self, intrinsics: Intrinsics, world_from_camera: np.ndarray) -> Render:
        table_from_world = self.table_from_world()
        light = table_from_world[:3, :3] @ np.asarray(LIGHT_DIRECTION)
        lighting = Lighting(light, intensity=1.0 if self.lights_on else 0.25)
        return self.scene.render(intrinsics, table_from_world @ world_from_camera, lighting)

    def other_emitters_on(self, name: str) -> list[str]:
        with self._lock:
            return [n for n, on in self.emitters.items() if on and n != name]


class _Stream:
    """Refuses concurrent use of one stream, as a driver would."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._busy = threading.Lock()

    def __enter__(self) -> None:
        if not self._busy.acquire(blocking=False):
            raise DeviceError(f"{self.name}: already capturing (one frame at a time)")

    def __exit__(self, *exc: object) -> None:
        self._busy.release()


class SimTurntable(Turntable):
    def __init__(self, world: World, clock: VirtualClock, timings: DeviceTimings) -> None:
        self.world, self.clock, self.timings = world, clock, timings

    def start(self) -> None:
        self.clock.sleep(self.timings.photobench_startup)

    def rotate_to(self, angle_deg: float) -> None:
        if not np.isfinite(angle_deg):
            raise DeviceError(f"turntable: expected a finite angle, got {angle_deg}")
        self.clock.sleep(self.timings.rotate)
        self.world.angle_deg = round(float(angle_deg) * 2) / 2 % 360

    @property
    def angle_deg(self) -> float:
        return self.world.angle_deg


class SimLights(Lights):
    def __init__(self, world: World) -> None:
        self.world = world

    def set(self, on: bool) -> None:
        self.world.lights_on = bool(on)


class SimCanon(RGBCamera):
    def __init__(self, name: str, world: World, clock: VirtualClock,
                 timings: DeviceTimings) -> None:
        self.name, self.world, self.clock, self.timings = name, world, clock, timings
        self.truth: CameraTruth = world.truth.cameras[name]
        self._stream = _Stream(name)

    def capture(self) -> np.ndarray:
        with self._stream:
            image = self.world.render(self.truth.intrinsics, self.truth.world_from_camera).rgb
            self.clock.sleep(self.timings.canon_capture)
        return image


class SimCarmine(RGBDCamera):
    def __init__(self, name: str, world: World, clock: VirtualClock, timings: DeviceTimings,
                 seed: int) -> None:
        self.name, self.world, self.clock, self.timings = name, world, clock, timings
        self.color_truth = world.truth.cameras[name]
        self.ir_truth = world.truth.cameras[f"{name}_ir"]
        self.depth_intrinsics = world.truth.depth_intrinsics[name]
        self.rng = np.random.default_rng(seed)
        self.streaming = False
        self._color, self._depth = _Stream(f"{name} colour"), _Stream(f"{name} depth")
        world.emitters[name] = True  # a Carmine powers up with its projector on

    def _check_streaming(self) -> None:
        if not self.streaming:
            raise DeviceError(f"{self.name}: streams are not started (call start_streams)")

    def start_streams(self) -> None:
        self.clock.sleep(self.timings.carmine_startup)
        self.streaming = True

    def stop_streams(self) -> None:
        self.clock.sleep(self.timings.shutdown)
        self.streaming = False

    def ir_emitter(self, on: bool) -> None:
        self._check_streaming()
        self.clock.sleep(self.timings.ir_emitter_on if on else self.timings.ir_emitter_off)
        with self.world._lock:
            self.world.emitters[self.name] = bool(on)

    def capture_color(self) -> np.ndarray:
        self._check_streaming()
        with self._color:
            image = self.world.render(self.color_truth.intrinsics,
                                      self.color_truth.world_from_camera).rgb
            self.clock.sleep(self.timings.carmine_color)
        return image

    def capture_depth(self) -> np.ndarray:
        self._check_streaming()
        with self._depth:
            units = self._depth_frame()
            self.clock.sleep(self.timings.carmine_depth)
        return units

    def _depth_frame(self) -> np.ndarray:
        shape = (self.depth_intrinsics.height, self.depth_intrinsics.width)
        if not self.world.emitters.get(self.name):
            return np.zeros(shape, np.uint16)  # no projected pattern, no depth
        depth = self.world.render(self.depth_intrinsics, self.ir_truth.world_from_camera).depth
        if self.world.settings.depth_noise:
            depth = kinect_depth_noise(depth, self.rng, focal=self.depth_intrinsics.fx)
        others = self.world.other_emitters_on(self.name)
        if others:
            self.world.interference_frames += 1
            depth = depth + self.rng.normal(0, 0.02, shape).astype(np.float32)
            depth[self.rng.random(shape) < 0.4] = np.nan
        return depth_to_units(depth)

    def capture_ir(self) -> np.ndarray:
        self._check_streaming()
        with self._depth:
            rgb = self.world.render(self.ir_truth.intrinsics, self.ir_truth.world_from_camera).rgb
            ir = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            if self.world.emitters.get(self.name):
                speckle = self.rng.random(ir.shape) < 0.08
                ir[speckle] = 255
            self.clock.sleep(self.timings.carmine_depth)
        return ir


@dataclass
class SimulatedRig:
    """A rig and the truth behind it (for benchmarks: never written into a scan)."""

    rig: Rig
    world: World
    truth: RigTruth
    settings: SimSettings


def build_simulated_rig(settings: SimSettings, mesh: TexturedMesh | Path | str | None,
                        board_on_table: bool = True) -> SimulatedRig:
    """A rig with ``mesh`` (a mesh folder or a loaded mesh; None for an empty table) on the
    turntable and the chessboard beside it."""
    if isinstance(mesh, (str, Path)):
        if not Path(mesh).is_dir():
            raise ScanInputError(f"mesh: expected a mesh folder (textured.obj + texture), got "
                                 f"{str(mesh)!r}")
        mesh = TexturedMesh.from_folder(mesh)
    truth = draw_truth(settings)
    scene = Scene()
    if mesh is not None:
        scene.add(mesh, on_table(mesh), OBJECT_ID)
    if board_on_table:
        scene.add(board_mesh(settings.board), table_from_plane(settings), BOARD_ID)
    return _assemble(scene, settings, truth)


def _assemble(scene: Scene, settings: SimSettings, truth: RigTruth) -> SimulatedRig:
    clock = VirtualClock()
    world = World(scene, settings, truth)
    timings = settings.timings
    canons: list[RGBCamera] = [SimCanon(f"N{n}", world, clock, timings)
                               for n in settings.cameras]
    carmines: list[RGBDCamera] = [SimCarmine(f"NP{n}", world, clock, timings, settings.seed * 7 + n)
                                  for n in settings.cameras]
    rig = Rig(SimTurntable(world, clock, timings), SimLights(world), canons, carmines, clock)
    return SimulatedRig(rig, world, truth, settings)


def calibration_board_poses(settings: SimSettings, placements: int) -> list[np.ndarray]:
    """Table-frame poses of the calibration board's plane, drawn from the seed: held near
    the turntable centre, its normal toward a random elevation of 20-110 degrees (past the
    overhead camera NP5 at 90) and azimuth +-35 degrees, rotated in its plane at random.

    The elevations go past 90 degrees so that NP5, the reference camera, sees the board
    tilted both ways along the arc. With normals only toward 20-70 degrees every board NP5
    saw leant the same way, and NP5's principal point along the arc traded against that
    tilt (Zhang on NP5's detected corners alone: 24 px off), which the joint solve turned
    into a rotation of the whole rig about NP5 (camera centres up to 3.5 mm off)."""
    rng = np.random.default_rng(settings.seed + 1000)
    poses = []
    for _ in range(placements):
        elevation = rng.uniform(20, 110)
        azimuth = rng.uniform(-35, 35)
        # The plane faces +z; turn +z toward the arc, which lies along -x.
        face = Rotation.from_euler("zy", [azimuth, -(90 - elevation)], degrees=True)
        spin = Rotation.from_euler("z", rng.uniform(-40, 40), degrees=True)
        H = np.eye(4)
        H[:3, :3] = (face * spin).as_matrix()
        H[:3, 3] = (rng.normal(0, 0.04), rng.normal(0, 0.05), 0.1 + rng.normal(0, 0.03))
        poses.append(H)
    return poses


def build_calibration_rig(settings: SimSettings, placements: int,
                          board: BoardSpec = CALIBRATION_BOARD,
                          ) -> tuple[SimulatedRig, Callable[[int], None], list[np.ndarray]]:
    """A rig with an empty turntable, a ``place_board(k)`` that holds the board in its k-th
    pose, and those poses (table frame = world frame: the turntable stays at 0)."""
    sim = build_simulated_rig(settings, None, board_on_table=False)
    poses = calibration_board_poses(settings, placements)
    mesh = board_mesh(board)

    def place_board(k: int) -> None:
        scene = Scene()
        scene.add(mesh, poses[k], BOARD_ID)
        sim.world.scene = scene
        scene.render(Intrinsics(1, 1, 0, 0, 1, 1), np.eye(4))

    board_poses = [pose @ board.plane_from_board() for pose in poses]
    return sim, place_board, board_poses
