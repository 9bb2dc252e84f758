"""Capturing calibration data (Section 4.2): for each placement of the calibration board,
every Canon and Carmine colour camera takes an image, each Carmine takes an IR image with
its emitter off (under the external IR light), and then, one Carmine at a time, a depth map
with its emitter on. The board must stay still through one placement.

Files (``calibration/`` of the rig's calibration dataset):
``{cam}_{k}.png`` for N1..N5 and NP1..NP5 colour, ``NP{n}_ir_{k}.png``, ``NP{n}_{k}.h5``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import formats
from .capture import Progress, _no_progress, depth_with_emitter
from .devices import Rig
from .errors import ScanInputError
from .store import FileStore

FOLDER = "calibration"


def image_path(camera: str, placement: int) -> str:
    return f"{FOLDER}/{camera}_{placement}.png"


def ir_path(carmine: str, placement: int) -> str:
    return f"{FOLDER}/{carmine}_ir_{placement}.png"


def depth_path(carmine: str, placement: int) -> str:
    return f"{FOLDER}/{carmine}_{placement}.h5"


def capture_calibration(rig: Rig, store: FileStore, placements: int,
                        place_board: Callable[[int], None],
                        progress: Progress = _no_progress) -> None:
    """Capture ``placements`` board placements into ``store`` (``place_board(k)`` puts the
    board in its k-th pose: an operator on a real rig)."""
    if not isinstance(placements, int) or placements < 3:
        raise ScanInputError(f"placements: expected at least 3 board placements (Zhang's "
                             f"method needs several views), got {placements!r}")
    for carmine in rig.carmines:
        carmine.start_streams()
        carmine.ir_emitter(False)
    for k in range(placements):
        place_board(k)
        for camera in rig.canons:
            store.write_bytes(image_path(camera.name, k),
                              formats.encode_image(camera.capture(), ".png"))
        for carmine in rig.carmines:
            store.write_bytes(image_path(carmine.name, k),
                              formats.encode_image(carmine.capture_color(), ".png"))
            store.write_bytes(ir_path(carmine.name, k),
                              formats.encode_image(carmine.capture_ir(), ".png"))
        for carmine in rig.carmines:
            units: np.ndarray = depth_with_emitter(carmine)
            store.write_bytes(depth_path(carmine.name, k), formats.encode_h5({"depth": units}))
        store.checkpoint()
        progress((k + 1) / placements, f"board placement {k + 1}/{placements}")
    for carmine in rig.carmines:
        carmine.stop_streams()
