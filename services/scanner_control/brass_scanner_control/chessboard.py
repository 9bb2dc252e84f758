"""Chessboard corner detection for calibration and turntable poses (Section 4.2): find the
board on a downscaled copy of the image (fast on 12 MP Canon frames), then refine every
corner with ``cornerSubPix`` at full resolution. Corners come back in the board's own row-major
order: OpenCV may start from either end of the grid, so the order is fixed by the colour of
the first inner square (dark on our boards; a board whose first square is light is found
reversed)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import ChessboardNotFoundError, ScanInputError

DETECT_WIDTH = 1000  # pixels: larger images are downscaled to this width to search


@dataclass(frozen=True)
class Board:
    """Inner corners (rows, columns) and square side; the first inner square is dark."""

    inner: tuple[int, int] = (6, 9)
    square_m: float = 0.025

    def object_points(self) -> np.ndarray:
        rows, cols = self.inner
        j, i = np.meshgrid(np.arange(cols), np.arange(rows))
        return np.stack([j.ravel() * self.square_m, i.ravel() * self.square_m,
                         np.zeros(rows * cols)], 1)

    @property
    def center(self) -> np.ndarray:
        rows, cols = self.inner
        return np.array([(cols - 1) / 2 * self.square_m, (rows - 1) / 2 * self.square_m, 0.0])


def _gray(image: np.ndarray) -> np.ndarray:
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    raise ScanInputError(f"image: expected (H, W) or (H, W, 3), got {image.shape}")


def _first_square_dark(gray: np.ndarray, corners: np.ndarray, cols: int) -> bool:
    quad = corners[[0, 1, cols, cols + 1]]
    x, y = np.round(quad.mean(axis=0)).astype(int)
    first = float(gray[np.clip(y, 0, gray.shape[0] - 1), np.clip(x, 0, gray.shape[1] - 1)])
    last_quad = corners[[-1, -2, -1 - cols, -2 - cols]]
    lx, ly = np.round(last_quad.mean(axis=0)).astype(int)
    last = float(gray[np.clip(ly, 0, gray.shape[0] - 1), np.clip(lx, 0, gray.shape[1] - 1)])
    return first < last


def find_corners(image: np.ndarray, board: Board, view: str) -> np.ndarray:
    """(rows*cols, 2) sub-pixel corners of ``board`` in ``image``; raises
    :class:`ChessboardNotFoundError` naming ``view`` when the board is not (fully) seen."""
    gray = _gray(image)
    rows, cols = board.inner
    scale = min(1.0, DETECT_WIDTH / gray.shape[1])
    small = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale,
                                                 interpolation=cv2.INTER_AREA)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(small, (cols, rows), flags=flags)
    if not found:
        raise ChessboardNotFoundError(f"{view}: chessboard with {cols}x{rows} inner corners "
                                      "not found")
    corners = corners.reshape(-1, 2).astype(np.float32)
    if scale != 1.0:
        corners = (corners + 0.5) / scale - 0.5
    # The refinement window: a third of the smallest corner spacing, at least 2 px.
    spacing = np.linalg.norm(np.diff(corners.reshape(rows, cols, 2), axis=1), axis=2).min()
    half = int(max(2, min(15, spacing / 3)))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    refined = cv2.cornerSubPix(gray, corners.reshape(-1, 1, 2), (half, half), (-1, -1),
                               criteria).reshape(-1, 2)
    if not _first_square_dark(gray, refined, cols):
        refined = refined[::-1].copy()
    return refined.astype(np.float64)
