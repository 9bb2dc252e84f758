"""The BigBIRD / YCB on-disk layout of one scanned object, written and read through a
:class:`FileStore` (Section 4.4.1 lists the parts):

    N{n}_{angle}.jpg            Canon T3 images           NP{n}_{angle}.jpg   Carmine colour
    NP{n}_{angle}.h5            depth: dataset 'depth', uint16, 100 um units, 0 = missing
    masks/{cam}_{angle}_mask.pbm   segmentation masks, object black
    calibration.h5              see calibration_model
    poses/NP5_{angle}_pose.h5   H_table_from_reference_camera, board_frame_offset
    poses/turntable.h5          center, normal (reference-camera frame)
    clouds/NP{n}_{angle}.pcd    segmented clouds (table frame)
    clouds/merged_cloud.ply     meshes/poisson.ply

The reader also loads objects downloaded from the BigBIRD/YCB sites, whose calibration files
may use the older key names (``NP{n}_depth_scale``) and lack the IR distortion.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from . import formats
from .calibration_model import (
    CameraCalibration,
    DepthCalibration,
    RigCalibration,
    depth_K_from_ir,
)
from .errors import LayoutError, MissingViewError, PartialScanError, ScanInputError
from .store import FileStore

CARMINES = ("NP1", "NP2", "NP3", "NP4", "NP5")
CANONS = ("N1", "N2", "N3", "N4", "N5")
REFERENCE = "NP5"
_VIEW = re.compile(r"^(N|NP)([1-9])_(\d+)\.(jpg|h5)$")


def angle_name(angle_deg: float) -> str:
    """BigBIRD names views by whole degrees."""
    if abs(angle_deg - round(angle_deg)) > 1e-9 or not 0 <= angle_deg < 360:
        raise ScanInputError(f"angle: expected a whole number of degrees in [0, 360), got "
                             f"{angle_deg}")
    return str(round(angle_deg))


def rgb_path(camera: str, angle: float) -> str:
    return f"{camera}_{angle_name(angle)}.jpg"


def depth_path(camera: str, angle: float) -> str:
    return f"{camera}_{angle_name(angle)}.h5"


def mask_path(camera: str, angle: float) -> str:
    return f"masks/{camera}_{angle_name(angle)}_mask.pbm"


def pose_path(angle: float) -> str:
    return f"poses/{REFERENCE}_{angle_name(angle)}_pose.h5"


def cloud_path(camera: str, angle: float) -> str:
    return f"clouds/{camera}_{angle_name(angle)}.pcd"


CALIBRATION = "calibration.h5"
TURNTABLE = "poses/turntable.h5"
MERGED_CLOUD = "clouds/merged_cloud.ply"
POISSON = "meshes/poisson.ply"


@dataclass(frozen=True)
class TablePose:
    """The turntable board's pose at one stop."""

    H_table_from_ref: np.ndarray   # 4x4
    board_frame_offset: np.ndarray  # (3,) board origin -> turntable centre, board frame


class ObjectWriter:
    """Writes one object's files; :meth:`begin` refuses a folder that already holds a scan."""

    def __init__(self, store: FileStore) -> None:
        self.store = store

    def begin(self) -> None:
        existing = self.store.listdir("")
        if existing:
            raise PartialScanError(
                f"{self.store.describe('.')} already holds {len(existing)} entries "
                f"(e.g. {existing[:3]}); a scan is never overwritten: choose a new name")

    def rgb(self, camera: str, angle: float, image: np.ndarray) -> None:
        self.store.write_bytes(rgb_path(camera, angle), formats.encode_image(image, ".jpg"))

    def depth(self, camera: str, angle: float, units: np.ndarray) -> None:
        if units.dtype != np.uint16:
            raise LayoutError(f"{depth_path(camera, angle)}: expected uint16 depth units, got "
                              f"{units.dtype}")
        self.store.write_bytes(depth_path(camera, angle), formats.encode_h5({"depth": units}))

    def mask(self, camera: str, angle: float, mask: np.ndarray) -> None:
        self.store.write_bytes(mask_path(camera, angle), formats.encode_pbm(mask))

    def table_pose(self, angle: float, pose: TablePose) -> None:
        self.store.write_bytes(pose_path(angle), formats.encode_h5(
            {"H_table_from_reference_camera": pose.H_table_from_ref,
             "board_frame_offset": pose.board_frame_offset}))

    def turntable(self, center: np.ndarray, normal: np.ndarray) -> None:
        self.store.write_bytes(TURNTABLE, formats.encode_h5({"center": center,
                                                             "normal": normal}))

    def cloud(self, path: str, points: np.ndarray, colors: np.ndarray | None) -> None:
        self.store.write_bytes(path, formats.encode_cloud(points, colors, path[-4:]))

    def mesh(self, vertices: np.ndarray, triangles: np.ndarray) -> None:
        self.store.write_bytes(POISSON, formats.encode_mesh(vertices, triangles))

    def calibration(self, calibration: RigCalibration) -> None:
        self.store.write_bytes(CALIBRATION, formats.encode_h5(calibration_datasets(calibration)))

    def checkpoint(self) -> None:
        self.store.checkpoint()


def calibration_datasets(cal: RigCalibration) -> dict[str, np.ndarray | float]:
    """``calibration.h5``'s datasets, under the layout's key names."""
    out: dict[str, np.ndarray | float] = {}
    for name, cam in cal.cameras.items():
        out[f"H_{name}_from_{cal.reference}"] = cam.H_from_ref
        out[f"{name}_rgb_K"] = cam.K
        out[f"{name}_rgb_d"] = cam.d
        out[f"{name}_rgb_size"] = np.array([cam.width, cam.height])
    for name, dep in cal.depth.items():
        out[f"H_{name}_ir_from_{cal.reference}"] = dep.H_ir_from_ref
        out[f"{name}_ir_K"] = dep.ir_K
        out[f"{name}_ir_d"] = dep.ir_d
        out[f"{name}_depth_K"] = dep.depth_K
        out[f"{name}_ir_depth_scale"] = dep.depth_scale
        out[f"{name}_ir_depth_bias"] = dep.depth_bias
        out[f"{name}_depth_size"] = np.array([dep.width, dep.height])
    return out


def _first(data: dict[str, np.ndarray], keys: list[str], name: str) -> np.ndarray | None:
    for key in keys:
        if key in data:
            return data[key]
    return None


def parse_calibration(data: dict[str, np.ndarray], name: str = CALIBRATION,
                      reference: str = REFERENCE) -> RigCalibration:
    """A :class:`RigCalibration` from ``calibration.h5``'s datasets (current or older keys)."""
    cal = RigCalibration(reference=reference)
    for camera in (*CANONS, *CARMINES):
        K = _first(data, [f"{camera}_rgb_K"], name)
        if K is None:
            continue
        H = _first(data, [f"H_{camera}_from_{reference}"], name)
        if H is None:
            H = np.eye(4) if camera == reference else None
        if H is None:
            raise LayoutError(f"{name}: has {camera}_rgb_K but no H_{camera}_from_{reference}")
        d = _first(data, [f"{camera}_rgb_d"], name)
        size = _first(data, [f"{camera}_rgb_size"], name)
        w, h = (int(size[0]), int(size[1])) if size is not None else (0, 0)
        cal.cameras[camera] = CameraCalibration(np.asarray(K, float).reshape(3, 3),
                                                _dist(d), np.asarray(H, float), w, h)
    for camera in CARMINES:
        ir_K = _first(data, [f"{camera}_ir_K"], name)
        if ir_K is None:
            continue
        H = _first(data, [f"H_{camera}_ir_from_{reference}"], name)
        if H is None:
            raise LayoutError(f"{name}: has {camera}_ir_K but no H_{camera}_ir_from_{reference}")
        depth_K = _first(data, [f"{camera}_depth_K"], name)
        ir_K = np.asarray(ir_K, float).reshape(3, 3)
        scale = _first(data, [f"{camera}_ir_depth_scale", f"{camera}_depth_scale"], name)
        bias = _first(data, [f"{camera}_ir_depth_bias", f"{camera}_depth_bias"], name)
        size = _first(data, [f"{camera}_depth_size"], name)
        w, h = (int(size[0]), int(size[1])) if size is not None else (640, 480)
        cal.depth[camera] = DepthCalibration(
            ir_K, _dist(_first(data, [f"{camera}_ir_d"], name)),
            depth_K_from_ir(ir_K) if depth_K is None else np.asarray(depth_K, float),
            np.asarray(H, float),
            1.0 if scale is None else float(np.asarray(scale).ravel()[0]),
            0.0 if bias is None else float(np.asarray(bias).ravel()[0]), w, h)
    if not cal.depth:
        raise LayoutError(f"{name}: no Carmine IR calibration (expected keys like NP1_ir_K)")
    return cal


def _dist(d: np.ndarray | None) -> np.ndarray:
    out = np.zeros(5)
    if d is not None:
        flat = np.asarray(d, float).ravel()[:5]
        out[: len(flat)] = flat
    return out


class ObjectReader:
    """Reads one object's folder in the layout (ours or a downloaded BigBIRD/YCB one)."""

    def __init__(self, store: FileStore) -> None:
        self.store = store

    def angles(self, camera: str = REFERENCE) -> list[int]:
        """The turntable angles with a depth map (or, failing that, an image) of ``camera``."""
        found: dict[str, set[int]] = {"h5": set(), "jpg": set()}
        for entry in self.store.listdir(""):
            match = _VIEW.match(entry)
            if match and f"{match[1]}{match[2]}" == camera:
                found[match[4]].add(int(match[3]))
        return sorted(found["h5"] or found["jpg"])

    def _bytes(self, path: str, missing: type[LayoutError] = MissingViewError) -> bytes:
        if not self.store.exists(path):
            raise missing(f"{self.store.describe(path)}: view is missing")
        return self.store.read_bytes(path)

    def rgb(self, camera: str, angle: float) -> np.ndarray:
        path = rgb_path(camera, angle)
        return formats.decode_image(self._bytes(path), self.store.describe(path))

    def depth_units(self, camera: str, angle: float) -> np.ndarray:
        path = depth_path(camera, angle)
        where = self.store.describe(path)
        data = formats.decode_h5(self._bytes(path), where)
        if "depth" not in data:
            raise LayoutError(f"{where}: has no dataset 'depth' (found {sorted(data)})")
        depth = data["depth"]
        if depth.ndim != 2 or depth.dtype.kind not in "ui":
            raise LayoutError(f"{where}: 'depth' should be a 2-D integer array in 100 um "
                              f"units, got {depth.dtype} {depth.shape}")
        return depth.astype(np.uint16)

    def mask(self, camera: str, angle: float) -> np.ndarray:
        path = mask_path(camera, angle)
        return formats.decode_pbm(self._bytes(path), self.store.describe(path))

    def calibration(self) -> RigCalibration:
        where = self.store.describe(CALIBRATION)
        return parse_calibration(formats.decode_h5(self._bytes(CALIBRATION, LayoutError),
                                                   where), where)

    def table_pose(self, angle: float) -> TablePose:
        path = pose_path(angle)
        where = self.store.describe(path)
        data = formats.decode_h5(self._bytes(path), where)
        if "H_table_from_reference_camera" not in data:
            raise LayoutError(f"{where}: has no 'H_table_from_reference_camera'")
        H = np.asarray(data["H_table_from_reference_camera"], float)
        if H.shape != (4, 4) or not np.isfinite(H).all():
            raise LayoutError(f"{where}: H_table_from_reference_camera should be a finite 4x4")
        return TablePose(H, np.asarray(data.get("board_frame_offset", np.zeros(3)), float))

    def turntable(self) -> tuple[np.ndarray, np.ndarray]:
        where = self.store.describe(TURNTABLE)
        data = formats.decode_h5(self._bytes(TURNTABLE, LayoutError), where)
        return np.asarray(data["center"], float), np.asarray(data["normal"], float)

    def cloud(self, path: str) -> tuple[np.ndarray, np.ndarray | None]:
        return formats.decode_cloud(self._bytes(path, LayoutError), self.store.describe(path))

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        return formats.decode_mesh(self._bytes(POISSON, LayoutError),
                                   self.store.describe(POISSON))
