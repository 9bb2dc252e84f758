"""Joint calibration of the rig (Section 4.2) from the files of a calibration capture.

1. Chessboard corners in every colour and IR image (``chessboard.find_corners``).
2. Intrinsics of every camera initialised with OpenCV's ``calibrateCamera`` (Zhang), the
   board poses with ``solvePnP``, and each camera's transform from the reference camera
   (NP5's colour camera) from the placements both see.
3. One sparse least-squares problem (``sparse_lm``) over all intrinsics, extrinsics and board
   placements (and, optionally, each Carmine's depth scale and bias), with
   - reprojection of the board corners into every camera that saw them (pixels),
   - the intrinsic cost of each RGB-D system (Le and Ng; Section 4.2.1): its corners, back-
     projected with the measured depth, must keep the board's corner spacing, lie on lines
     along the rows and on one plane (metres, weighted by the depth noise),
   - the extrinsic cost: those RGB-D points, moved into the reference frame, must agree with
     the board corners the cameras agree on,
   - the source's epipolar term for each stereo pair (a Canon and the Carmine colour camera
     on its mount): Sampson distance of u1^T F u2, F from the current parameters (pixels).
   Here the 3-D systems agree through shared board placements (the corners every system must
   reproduce) rather than pairwise, which is the same constraint with fewer residuals.
The depth intrinsics are the IR ones moved by the depth-from-IR offset (-4.8, -3.9) px.
This module reads files only; it never imports the simulator.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from . import camera_model as cm
from . import formats
from .calibration_capture import FOLDER
from .calibration_model import (
    DEPTH_FROM_IR_OFFSET,
    CameraCalibration,
    DepthCalibration,
    RigCalibration,
    depth_K_from_ir,
)
from .chessboard import Board, find_corners
from .errors import ChessboardNotFoundError, LayoutError, ScanInputError
from .sparse_lm import levenberg_marquardt
from .store import FileStore

REFERENCE = "NP5"
_FILE = re.compile(r"^(N\d|NP\d)(_ir)?_(\d+)\.(png|jpg|h5)$")
DEPTH_SIGMA_M = 0.001  # weight of the metric terms: a Carmine depth at 0.75 m (3x3 median)


@dataclass
class CameraReport:
    views: int
    missed: list[int]
    rms_initial_px: float
    rms_zhang_px: float
    rms_final_px: float = float("nan")


@dataclass
class CalibrationResult:
    calibration: RigCalibration
    cameras: dict[str, CameraReport]
    board_poses: dict[int, np.ndarray]       # placement -> H_ref_from_board
    cost_initial: float = 0.0
    cost_final: float = 0.0
    iterations: int = 0
    depth_rms_m: dict[str, float] = field(default_factory=dict)

    def table(self) -> str:
        lines = [f"{'camera':8s} {'views':>5s} {'Zhang px':>9s} {'joint px':>9s}"]
        for name, rep in sorted(self.cameras.items()):
            lines.append(f"{name:8s} {rep.views:5d} {rep.rms_zhang_px:9.3f} "
                         f"{rep.rms_final_px:9.3f}")
        return "\n".join(lines)


@dataclass
class CalibrationViews:
    """What calibration uses of the images: corners, image sizes, depth maps."""

    corners: dict[str, dict[int, np.ndarray]]  # camera -> placement -> (N, 2)
    sizes: dict[str, tuple[int, int]]          # camera -> (width, height)
    depth: dict[str, dict[int, np.ndarray]]    # carmine -> placement -> depth (m)
    missed: dict[str, list[int]]


def _list_files(store: FileStore) -> dict[tuple[str, int], list[str]]:
    files: dict[tuple[str, int], list[str]] = {}
    for entry in store.listdir(FOLDER):
        match = _FILE.match(entry)
        if match is None:
            continue
        camera = match[1] + ("_ir" if match[2] else "")
        if match[4] == "h5":
            camera = match[1] + "_depth"
        files.setdefault((camera, int(match[3])), []).append(entry)
    if not files:
        raise LayoutError(f"{store.describe(FOLDER)}: no calibration images (expected files "
                          "like N1_0.png, NP1_0.png, NP1_ir_0.png, NP1_0.h5)")
    return files


def detect(store: FileStore, board: Board, corner_noise_px: float = 0.0,
           seed: int = 0) -> CalibrationViews:
    """Corners of every calibration image; ``corner_noise_px`` adds Gaussian noise to the
    detections (to measure the optimiser at a known corner noise)."""
    rng = np.random.default_rng(seed)
    views = CalibrationViews({}, {}, {}, {})
    for (camera, k), (entry, *_) in sorted(_list_files(store).items()):
        path = f"{FOLDER}/{entry}"
        data = store.read_bytes(path)
        if camera.endswith("_depth"):
            units = formats.decode_h5(data, store.describe(path)).get("depth")
            if units is None or units.ndim != 2:
                raise LayoutError(f"{store.describe(path)}: expected a 2-D dataset 'depth'")
            views.depth.setdefault(camera[:-6], {})[k] = formats.units_to_depth(units)
            continue
        image = formats.decode_image(data, store.describe(path), gray=True)
        views.sizes[camera] = (image.shape[1], image.shape[0])
        try:
            corners = find_corners(image, board, store.describe(path))
        except ChessboardNotFoundError:
            views.missed.setdefault(camera, []).append(k)
            continue
        if corner_noise_px > 0:
            corners = corners + rng.normal(0, corner_noise_px, corners.shape)
        views.corners.setdefault(camera, {})[k] = corners
    return views


def _rms(residual: np.ndarray) -> float:
    return float(np.sqrt(np.mean(residual.reshape(-1, 2) ** 2) * 2)) if residual.size else 0.0


def _zhang(views: CalibrationViews, board: Board) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """Per-camera intrinsics (packed) from OpenCV's calibrateCamera."""
    intrinsics, rms = {}, {}
    obj = board.object_points().astype(np.float32)
    for camera, seen in views.corners.items():
        if len(seen) < 3:
            raise ChessboardNotFoundError(
                f"camera {camera}: the board was found in only {len(seen)} calibration "
                f"images (placements {sorted(seen)}); at least 3 are needed")
        flags = cv2.CALIB_FIX_K3
        err, K, d, _, _ = cv2.calibrateCamera(
            [obj] * len(seen), [c.astype(np.float32) for c in seen.values()],
            views.sizes[camera], None, None, flags=flags)
        intrinsics[camera] = cm.pack_intrinsics(K, d.ravel())
        rms[camera] = float(err)
    return intrinsics, rms


def _pnp(corners: np.ndarray, board: Board, p: np.ndarray) -> np.ndarray:
    K, d = cm.unpack_intrinsics(p)
    ok, rvec, tvec = cv2.solvePnP(board.object_points(), corners, K, d,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ChessboardNotFoundError("solvePnP failed on a detected board")
    H = np.eye(4)
    H[:3, :3] = cv2.Rodrigues(rvec)[0]
    H[:3, 3] = tvec.ravel()
    return H


def _mean_transform(transforms: list[np.ndarray]) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3] = Rotation.from_matrix(np.stack([T[:3, :3] for T in transforms])).mean().as_matrix()
    H[:3, 3] = np.median(np.stack([T[:3, 3] for T in transforms]), axis=0)
    return H


def _initial_extrinsics(views: CalibrationViews, board: Board, intr: dict[str, np.ndarray]
                        ) -> tuple[dict[str, np.ndarray], dict[int, np.ndarray]]:
    """H_cam_from_ref per camera and H_ref_from_board per placement (solvePnP)."""
    if REFERENCE not in views.corners:
        raise ChessboardNotFoundError(f"camera {REFERENCE} (the reference): the board was not "
                                      "found in any calibration image")
    poses = {cam: {k: _pnp(c, board, intr[cam]) for k, c in seen.items()}
             for cam, seen in views.corners.items()}
    ref = poses[REFERENCE]
    extr = {REFERENCE: np.eye(4)}
    for cam, seen in poses.items():
        if cam == REFERENCE:
            continue
        shared = [H @ np.linalg.inv(ref[k]) for k, H in seen.items() if k in ref]
        if not shared:
            raise ChessboardNotFoundError(f"camera {cam}: shares no calibration placement "
                                          f"with {REFERENCE}; cannot place it in the rig")
        extr[cam] = _mean_transform(shared)
    boards: dict[int, np.ndarray] = {}
    placements = sorted({k for seen in poses.values() for k in seen})
    for k in placements:
        estimates = [np.linalg.inv(extr[cam]) @ seen[k] for cam, seen in poses.items()
                     if k in seen]
        boards[k] = ref[k] if k in ref else _mean_transform(estimates)
    return extr, boards


def _depth_at(depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Median valid depth of the 3x3 window at each (u, v); NaN where none."""
    h, w = depth.shape
    out = np.full(len(pixels), np.nan)
    for i, (u, v) in enumerate(np.round(pixels).astype(int)):
        if 1 <= u < w - 1 and 1 <= v < h - 1:
            window = depth[v - 1:v + 2, u - 1:u + 2]
            if np.isfinite(window).any():
                out[i] = np.nanmedian(window)
    return out


class _Problem:
    """Parameter layout and residuals of the joint optimisation."""

    def __init__(self, views: CalibrationViews, board: Board, intr: dict[str, np.ndarray],
                 extr: dict[str, np.ndarray], boards: dict[int, np.ndarray],
                 fit_depth_scale: bool = False,
                 pixel_sigma: dict[str, float] | None = None) -> None:
        self.board, self.obj = board, board.object_points()
        self.pixel_sigma = {c: max(0.05, (pixel_sigma or {}).get(c, 0.3))
                            for c in views.corners}
        self.cameras = sorted(views.corners)
        self.placements = sorted(boards)
        self.carmines = sorted(c for c in views.depth if f"{c}_ir" in views.corners)
        n = 0
        self.i_intr, self.i_extr, self.i_board, self.i_depth = {}, {}, {}, {}
        for cam in self.cameras:
            self.i_intr[cam] = n
            n += cm.INTRINSICS
            if cam != REFERENCE:
                self.i_extr[cam] = n
                n += 6
        for k in self.placements:
            self.i_board[k] = n
            n += 6
        for cam in self.carmines if fit_depth_scale else ():
            self.i_depth[cam] = n
            n += 2
        self.size = n
        x0 = np.zeros(n)
        for cam in self.cameras:
            x0[self.i_intr[cam]:self.i_intr[cam] + 8] = intr[cam]
            if cam != REFERENCE:
                x0[self.i_extr[cam]:self.i_extr[cam] + 6] = cm.pack_transform(extr[cam])
        for k in self.placements:
            x0[self.i_board[k]:self.i_board[k] + 6] = cm.pack_transform(boards[k])
        for start in self.i_depth.values():
            x0[start:start + 2] = (1.0, 0.0)
        self.x0 = x0
        self.observations = [(cam, k, c) for cam in self.cameras
                             for k, c in sorted(views.corners[cam].items()) if k in boards]
        # RGB-D systems: IR corners with the depth measured at them.
        self.rgbd = []
        offset = np.asarray(DEPTH_FROM_IR_OFFSET)
        for cam in self.carmines:
            for k, corners in sorted(views.corners[f"{cam}_ir"].items()):
                if k in views.depth[cam] and k in boards:
                    z = _depth_at(views.depth[cam][k], corners + offset)
                    if np.isfinite(z).sum() >= len(z) // 2:
                        self.rgbd.append((cam, k, corners, z))
        mounts = [(f"N{c[2:]}", c) for c in self.cameras
                  if re.fullmatch(r"NP\d", c) and f"N{c[2:]}" in self.cameras]
        self.stereo = [(a, b, k, views.corners[a][k], views.corners[b][k])
                       for a, b in mounts for k in self.placements
                       if k in views.corners[a] and k in views.corners[b]]
        self.by_camera = []
        for cam in self.cameras:
            ks = [k for c, k, _ in self.observations if c == cam]
            if ks:
                self.by_camera.append((cam, ks, np.concatenate(
                    [obs for c, _, obs in self.observations if c == cam])))
        self.stereo_pairs = []
        for a, b in mounts:
            blocks = [(ua, ub) for a2, b2, _, ua, ub in self.stereo if (a2, b2) == (a, b)]
            if blocks:
                self.stereo_pairs.append((a, b, np.concatenate([u for u, _ in blocks]),
                                          np.concatenate([u for _, u in blocks])))
        rows, cols = board.inner
        grid = np.arange(rows * cols).reshape(rows, cols)
        self.pairs = np.concatenate([np.stack([grid[:, :-1].ravel(), grid[:, 1:].ravel()], 1),
                                     np.stack([grid[:-1].ravel(), grid[1:].ravel()], 1)])
        self.rows = grid

    def intr(self, x: np.ndarray, cam: str) -> np.ndarray:
        return x[self.i_intr[cam]:self.i_intr[cam] + 8]

    def extr(self, x: np.ndarray, cam: str) -> np.ndarray:
        if cam == REFERENCE:
            return np.eye(4)
        return cm.transform(x[self.i_extr[cam]:self.i_extr[cam] + 6])

    def board_pose(self, x: np.ndarray, k: int) -> np.ndarray:
        return cm.transform(x[self.i_board[k]:self.i_board[k] + 6])

    def board_corners(self, x: np.ndarray) -> dict[int, np.ndarray]:
        """Board corners of every placement in the reference frame."""
        start = self.i_board[self.placements[0]]
        rt = x[start:start + 6 * len(self.placements)].reshape(-1, 6)
        R = Rotation.from_rotvec(rt[:, :3]).as_matrix()
        points = np.einsum("kij,nj->kni", R, self.obj) + rt[:, None, 3:]
        return dict(zip(self.placements, points))

    def reprojection(self, x: np.ndarray) -> list[np.ndarray]:
        corners_ref = self.board_corners(x)
        out = []
        for cam, ks, detected in self.by_camera:
            H = self.extr(x, cam)
            points = cm.apply(H, np.concatenate([corners_ref[k] for k in ks]))
            out.append((cm.project(points, self.intr(x, cam)) - detected).ravel())
        return out

    def weighted_reprojection(self, x: np.ndarray) -> list[np.ndarray]:
        """Reprojection errors in units of each camera's corner noise (its Zhang RMS), so
        pixels and the metric terms' millimetres are weighed by what they can tell."""
        return [r / self.pixel_sigma[cam]
                for r, (cam, _, _) in zip(self.reprojection(x), self.by_camera)]

    def depth_scale(self, x: np.ndarray, cam: str) -> tuple[float, float]:
        if cam not in self.i_depth:
            return 1.0, 0.0
        scale, bias = x[self.i_depth[cam]:self.i_depth[cam] + 2]
        return float(scale), float(bias)

    def rgbd_points(self, x: np.ndarray, cam: str, corners: np.ndarray,
                    z_raw: np.ndarray) -> np.ndarray:
        scale, bias = self.depth_scale(x, cam)
        xy = cm.normalized(corners, self.intr(x, f"{cam}_ir"))
        z = scale * z_raw + bias
        return np.column_stack([xy * z[:, None], z])

    def metric(self, x: np.ndarray) -> list[np.ndarray]:
        out = []
        square = self.board.square_m
        corners_ref = self.board_corners(x)
        a, b = self.pairs[:, 0], self.pairs[:, 1]
        for cam, k, corners, z_raw in self.rgbd:
            q = self.rgbd_points(x, cam, corners, z_raw)
            valid = np.isfinite(z_raw)
            q = np.where(valid[:, None], q, 0.0)
            ok = valid[a] & valid[b]
            spacing = np.where(ok, np.linalg.norm(q[a] - q[b], axis=1) - square, 0.0)
            rows = q[self.rows]                                  # (R, C, 3)
            p0, p1 = rows[:, :1], rows[:, -1:]
            d = (p1 - p0) / np.maximum(np.linalg.norm(p1 - p0, axis=2, keepdims=True), 1e-9)
            rel = rows - p0
            off = rel - np.sum(rel * d, axis=2, keepdims=True) * d
            good = valid[self.rows] & valid[self.rows[:, :1]] & valid[self.rows[:, -1:]]
            line = np.where(good[..., None], off, 0.0).ravel()
            centre = q[valid].mean(axis=0)
            normal = np.linalg.svd(q[valid] - centre)[2][2]
            plane = np.where(valid, (q - centre) @ normal, 0.0)
            ref_points = cm.apply(np.linalg.inv(self.extr(x, f"{cam}_ir")), q)
            agree = np.where(valid[:, None], ref_points - corners_ref[k], 0.0).ravel()
            out.append(np.concatenate([spacing, line, plane, agree]) / DEPTH_SIGMA_M)
        return out

    def epipolar(self, x: np.ndarray) -> list[np.ndarray]:
        out = []
        for a, b, ua, ub in self.stereo_pairs:
            H_ab = self.extr(x, a) @ np.linalg.inv(self.extr(x, b))   # b frame -> a frame
            R, t = H_ab[:3, :3], H_ab[:3, 3]
            tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
            pa, pb = self.intr(x, a), self.intr(x, b)
            Ka, _ = cm.unpack_intrinsics(pa)
            Kb, _ = cm.unpack_intrinsics(pb)
            F = np.linalg.inv(Ka).T @ tx @ R @ np.linalg.inv(Kb)
            xa = np.column_stack([cm.normalized(ua, pa), np.ones(len(ua))]) @ Ka.T
            xb = np.column_stack([cm.normalized(ub, pb), np.ones(len(ub))]) @ Kb.T
            Fxb, Ftxa = xb @ F.T, xa @ F
            num = np.einsum("ij,ij->i", xa, Fxb)
            den = np.sqrt(Fxb[:, 0] ** 2 + Fxb[:, 1] ** 2 + Ftxa[:, 0] ** 2 + Ftxa[:, 1] ** 2)
            sigma = np.hypot(self.pixel_sigma[a], self.pixel_sigma[b])
            out.append(num / np.maximum(den, 1e-12) / sigma)
        return out

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate(self.weighted_reprojection(x) + self.metric(x)
                              + self.epipolar(x))

    def sparsity(self) -> lil_matrix:
        blocks: list[tuple[int, list[int]]] = []
        for cam, k, corners in self.observations:
            cols = [*self._intr_cols(cam), *self._extr_cols(cam), *self._board_cols(k)]
            blocks.append((corners.size, cols))
        for cam, k, corners, _ in self.rgbd:
            size = len(self.pairs) + self.rows.size * 3 + len(corners) + corners.shape[0] * 3
            cols = [*self._intr_cols(f"{cam}_ir"), *self._extr_cols(f"{cam}_ir"),
                    *self._board_cols(k), *self._depth_cols(cam)]
            blocks.append((size, cols))
        for a, b, ua, _ in self.stereo_pairs:
            cols = [*self._intr_cols(a), *self._intr_cols(b), *self._extr_cols(a),
                    *self._extr_cols(b)]
            blocks.append((len(ua), cols))
        total = sum(size for size, _ in blocks)
        pattern = lil_matrix((total, self.size), dtype=np.int8)
        row = 0
        for size, cols in blocks:
            for c in cols:
                pattern[row:row + size, c] = 1
            row += size
        return pattern

    def _intr_cols(self, cam: str) -> range:
        return range(self.i_intr[cam], self.i_intr[cam] + 8)

    def _extr_cols(self, cam: str) -> range:
        return range(0) if cam == REFERENCE else range(self.i_extr[cam], self.i_extr[cam] + 6)

    def _depth_cols(self, cam: str) -> range:
        start = self.i_depth.get(cam)
        return range(0) if start is None else range(start, start + 2)

    def _board_cols(self, k: int) -> range:
        return range(self.i_board[k], self.i_board[k] + 6)


def calibrate(store: FileStore, board: Board, corner_noise_px: float = 0.0,
              joint: bool = True, max_iterations: int = 60,
              fit_depth_scale: bool = False,
              views: CalibrationViews | None = None) -> CalibrationResult:
    """Calibrate the rig from the calibration images in ``store`` (or from corners already
    detected in them, ``views``)."""
    if views is None:
        views = detect(store, board, corner_noise_px)
    missing_ir = [c for c in views.depth if f"{c}_ir" not in views.corners]
    if missing_ir:
        raise ChessboardNotFoundError(f"cameras {[f'{c}_ir' for c in missing_ir]}: the board "
                                      "was not found in any IR image")
    unseen = sorted(set(views.sizes) - set(views.corners))
    if unseen:
        raise ChessboardNotFoundError(
            f"cameras {unseen}: the board was found in none of their calibration images "
            f"(placements {sorted(views.missed.get(unseen[0], []))})")
    intr, zhang_rms = _zhang(views, board)
    extr, boards = _initial_extrinsics(views, board, intr)
    problem = _Problem(views, board, intr, extr, boards, fit_depth_scale, zhang_rms)
    x = problem.x0
    initial = problem.reprojection(x)
    cost0 = float(0.5 * np.sum(problem.residuals(x) ** 2))
    result_cost, iterations = cost0, 0
    if joint:
        solution = levenberg_marquardt(problem.residuals, x, problem.sparsity().tocsc(),
                                       max_iterations=max_iterations)
        x, result_cost, iterations = solution.x, solution.cost, solution.iterations
    final = problem.reprojection(x)
    reports: dict[str, CameraReport] = {}
    for i, (cam, ks, _) in enumerate(problem.by_camera):
        reports[cam] = CameraReport(len(ks), sorted(views.missed.get(cam, [])),
                                    _rms(initial[i]), zhang_rms[cam], _rms(final[i]))
    return CalibrationResult(_rig_calibration(problem, x, views), reports,
                             {k: problem.board_pose(x, k) for k in problem.placements},
                             cost0, result_cost, iterations, _depth_rms(problem, x))


def _depth_rms(problem: _Problem, x: np.ndarray) -> dict[str, float]:
    errors: dict[str, list[np.ndarray]] = {}
    for cam, k, corners, z_raw in problem.rgbd:
        q = problem.rgbd_points(x, cam, corners, z_raw)
        ref = cm.apply(np.linalg.inv(problem.extr(x, f"{cam}_ir")), q)
        err = np.linalg.norm(ref - cm.apply(problem.board_pose(x, k), problem.obj), axis=1)
        errors.setdefault(cam, []).append(err[np.isfinite(err)])
    return {cam: float(np.sqrt(np.mean(np.concatenate(e) ** 2))) for cam, e in errors.items()}


def _rig_calibration(problem: _Problem, x: np.ndarray, views: CalibrationViews) -> RigCalibration:
    cal = RigCalibration(reference=REFERENCE)
    for cam in problem.cameras:
        if cam.endswith("_ir"):
            continue
        K, d = cm.unpack_intrinsics(problem.intr(x, cam))
        w, h = views.sizes[cam]
        cal.cameras[cam] = CameraCalibration(K, d, problem.extr(x, cam), w, h)
    for cam in problem.carmines:
        K, d = cm.unpack_intrinsics(problem.intr(x, f"{cam}_ir"))
        w, h = views.sizes[f"{cam}_ir"]
        scale, bias = problem.depth_scale(x, cam)
        cal.depth[cam] = DepthCalibration(K, d, depth_K_from_ir(K), problem.extr(x, f"{cam}_ir"),
                                          float(scale), float(bias), w, h)
    if not cal.depth:
        raise ScanInputError("calibration: no Carmine has both IR images and depth maps")
    return cal
