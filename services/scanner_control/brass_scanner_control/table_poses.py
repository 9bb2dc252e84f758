"""Turntable poses from the reference camera's images (Sections 4.1.1 and 4.3.2): the board
on the turntable is found in every NP5 colour image, its pose estimated with ``solvePnP``,
and the poses of all stops refined by plane equalisation. The table frame of a stop has its
origin on the turntable axis (the centre of the board's circle), z up, and turns with the
turntable, so clouds from every stop meet in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .calibration_model import CameraCalibration
from .chessboard import Board, find_corners
from .layout import REFERENCE, ObjectReader, TablePose
from .plane_equalize import Circle, plane_equalize

# The board on the turntable (6x9 inner corners of 25 mm, beside the object).
TURNTABLE_BOARD = Board((6, 9), 0.025)
FLIP = np.diag([1.0, -1.0, -1.0])  # board z points into the board (down): table z is up


@dataclass
class TablePoses:
    poses: dict[int, TablePose]            # angle -> pose
    raw_ref_from_board: dict[int, np.ndarray]
    circle: Circle


def board_pose(image: np.ndarray, camera: CameraCalibration, board: Board, view: str
               ) -> np.ndarray:
    """4x4 H_ref_from_board from one reference-camera image."""
    corners = find_corners(image, board, view)
    _, rvec, tvec = cv2.solvePnP(board.object_points(), corners, camera.K, camera.d)
    H = np.eye(4)
    H[:3, :3] = cv2.Rodrigues(rvec)[0]
    H[:3, 3] = tvec.ravel()
    return H


def table_poses(raw: dict[int, np.ndarray], equalize: bool = True) -> TablePoses:
    """Table poses of every stop from the raw board poses (angle -> H_ref_from_board)."""
    angles = sorted(raw)
    R = np.stack([raw[a][:3, :3] for a in angles])
    t = np.stack([raw[a][:3, 3] for a in angles])
    R_eq, t_eq, circle = plane_equalize(R, t)
    if not equalize:
        R_eq, t_eq = R, t
    up = -R_eq[:, :, 2].mean(axis=0)
    normal = circle.normal if circle.normal @ up > 0 else -circle.normal
    circle = Circle(circle.center, normal, circle.radius)
    poses = {}
    for a, Ri, ti in zip(angles, R_eq, t_eq):
        ref_from_table = np.eye(4)
        ref_from_table[:3, :3] = Ri @ FLIP
        ref_from_table[:3, 3] = circle.center
        offset = Ri.T @ (circle.center - ti)
        poses[a] = TablePose(np.linalg.inv(ref_from_table), offset)
    return TablePoses(poses, raw, circle)


def detect_table_poses(reader: ObjectReader, camera: CameraCalibration, angles: list[int],
                       board: Board = TURNTABLE_BOARD, equalize: bool = True) -> TablePoses:
    raw = {a: board_pose(reader.rgb(REFERENCE, a), camera, board,
                         reader.store.describe(f"{REFERENCE}_{a}.jpg")) for a in angles}
    return table_poses(raw, equalize)
