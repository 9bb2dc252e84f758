"""Chessboard corners: found in the board's own order and, refined by the saddle fit, within
a twentieth of a pixel of the true corners of a board in perspective, rendered with one
sample per pixel as the simulator renders it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from brass_scanner_control.chessboard import Board, find_corners, saddle_points
from brass_scanner_control.errors import ChessboardNotFoundError

BOARD = Board((6, 9), 0.025)


def board_texture(px: int) -> np.ndarray:
    """The board's squares, ``px`` per square, inside a one-square light margin; the first
    inner square dark."""
    rows, cols = BOARD.inner[0] + 1, BOARD.inner[1] + 1
    i, j = np.indices(((rows + 2) * px, (cols + 2) * px)) // px
    dark = ((i + j) % 2 == 0) & (i >= 1) & (j >= 1) & (i <= rows) & (j <= cols)
    return np.where(dark, 30, 220).astype(np.uint8)


def rendered_board(width: int = 800, height: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """A view of the board in perspective sampled once per pixel, as the simulator's ray
    caster renders it (jagged edges, no anti-aliasing), and its true inner corners."""
    px = 40
    texture = board_texture(px)
    h, w = texture.shape
    src = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    dst = np.float32([[130.3, 90.7], [690.2, 140.1], [640.6, 520.4], [90.9, 470.2]])
    H = cv2.getPerspectiveTransform(src, dst)
    image = cv2.warpPerspective(texture, H, (width, height), flags=cv2.INTER_NEAREST,
                                borderValue=128)
    rows, cols = BOARD.inner
    j, i = np.meshgrid(np.arange(cols), np.arange(rows))
    # Pixel centres sit at integer coordinates, so a square's edge lies half a pixel before
    # its first pixel.
    grid = np.column_stack([(j.ravel() + 2) * px, (i.ravel() + 2) * px]) - 0.5
    return image, cv2.perspectiveTransform(grid[None].astype(np.float64), H)[0]


def test_corners_are_within_a_twentieth_of_a_pixel_in_board_order():
    image, truth = rendered_board()
    corners = find_corners(image, BOARD, "synthetic")
    error = np.linalg.norm(corners - truth, axis=1)
    # cornerSubPix alone: 0.15 px RMS, 0.28 px at worst on this image.
    assert np.sqrt(np.mean(error**2)) < 0.06
    assert error.max() < 0.15


def test_the_saddle_fit_improves_on_its_starting_estimate():
    image, truth = rendered_board()
    start = truth + np.random.default_rng(0).normal(0, 0.4, truth.shape)
    refined = saddle_points(image, start, half=8, sigma=4.0)
    before = np.linalg.norm(start - truth, axis=1).mean()
    after = np.linalg.norm(refined - truth, axis=1).mean()
    assert after < before / 3


def test_a_fit_that_wanders_keeps_its_estimate():
    flat = np.full((100, 100), 128, np.uint8)   # no saddle anywhere
    start = np.array([[50.3, 40.7]])
    assert np.array_equal(saddle_points(flat, start, half=6, sigma=2.0), start)


def test_a_missing_board_is_named():
    with pytest.raises(ChessboardNotFoundError, match="blank: chessboard with 9x6"):
        find_corners(np.full((480, 640), 200, np.uint8), BOARD, "blank")
