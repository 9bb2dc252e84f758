"""Chessboard corner detection for calibration and turntable poses (Section 4.2): find the
board on a downscaled copy of the image (fast on 12 MP Canon frames), refine every corner
with ``cornerSubPix`` at full resolution, then move it to the saddle point of a quadratic
fitted to the smoothed image around it (Lucchese and Mitra, "Using saddle points for
subpixel feature detection in camera calibration targets", 2002). ``cornerSubPix`` alone
leaves about 0.25 px of error on the rendered boards (0.36 px on the overhead Carmine's);
the saddle fit halves it, because it uses the intensities of the whole window rather than
the gradients at the few edge pixels. Corners come back in the board's own row-major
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


def saddle_points(gray: np.ndarray, corners: np.ndarray, half: int, sigma: float,
                  iterations: int = 3) -> np.ndarray:
    """``corners`` (N, 2) moved to the saddle point of ``f = a x^2 + b xy + c y^2 + d x + e y
    + g``, fitted by Gaussian-weighted least squares to the ``(2 half + 1)^2`` window of the
    image smoothed by ``sigma`` px; a corner whose fit is no saddle, or whose saddle lies
    outside half the window, keeps its estimate (the fit has met another feature)."""
    smooth = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), sigma)
    r = np.arange(-half, half + 1, dtype=np.float64)
    dy, dx = (grid.ravel() for grid in np.meshgrid(r, r, indexing="ij"))
    design = np.column_stack([dx * dx, dx * dy, dy * dy, dx, dy, np.ones_like(dx)])
    weight = np.exp(-(dx * dx + dy * dy) / (2 * (half / 1.5) ** 2))[:, None]
    fit = np.linalg.solve(design.T @ (design * weight), (design * weight).T)  # (6, window)
    start = corners.astype(np.float64)
    out = start.copy()
    for _ in range(iterations):
        xs = (out[:, :1] + dx[None]).astype(np.float32)
        ys = (out[:, 1:] + dy[None]).astype(np.float32)
        values = cv2.remap(smooth, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        a, b, c, d, e = (values.astype(np.float64) @ fit[:5].T).T
        det = 4 * a * c - b * b
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.column_stack([(b * e - 2 * c * d) / det, (b * d - 2 * a * e) / det])
        moved = out + np.nan_to_num(step)
        # A saddle at all (a twist of at least 0.01 grey levels per px^2), and near.
        ok = (det < -1e-4) & (np.abs(moved - start).max(axis=1) < half / 2)
        out[ok] = moved[ok]
    return out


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
    # The saddle fit's window: a quarter of the spacing stays clear of the next corners.
    refined = saddle_points(gray, refined, max(2, round(float(spacing) / 4)),
                            max(0.7, float(spacing) / 8))
    if not _first_square_dark(gray, refined, cols):
        refined = refined[::-1].copy()
    return refined.astype(np.float64)
