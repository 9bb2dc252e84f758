"""The calibration of a rig as the layout stores it (``calibration.h5``): per camera the
intrinsic matrix, distortion and the transform from the reference camera (NP5's colour
camera), and for each Carmine its IR/depth intrinsics, IR extrinsics and depth scale/bias.

Camera names: Canons ``N1``..``N5``, Carmine colour ``NP1``..``NP5``; a Carmine's IR camera
is ``NP{n}_ir``. ``depth_K`` is ``ir_K`` shifted by the depth-from-IR offset (Section 4.2.1,
(-4.8, -3.9) px after Konolige and Mihelich)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DEPTH_FROM_IR_OFFSET = (-4.8, -3.9)


def depth_K_from_ir(ir_K: np.ndarray, offset: tuple[float, float] = DEPTH_FROM_IR_OFFSET
                    ) -> np.ndarray:
    """The depth image's intrinsics: the IR principal point moved by ``offset`` pixels."""
    K = np.array(ir_K, dtype=np.float64)
    K[0, 2] += offset[0]
    K[1, 2] += offset[1]
    return K


@dataclass
class CameraCalibration:
    K: np.ndarray                       # 3x3
    d: np.ndarray                       # OpenCV distortion (k1, k2, p1, p2, k3)
    H_from_ref: np.ndarray              # 4x4: point in reference frame -> this camera
    width: int = 0
    height: int = 0


@dataclass
class DepthCalibration:
    ir_K: np.ndarray
    ir_d: np.ndarray
    depth_K: np.ndarray
    H_ir_from_ref: np.ndarray
    depth_scale: float = 1.0
    depth_bias: float = 0.0
    width: int = 0
    height: int = 0


@dataclass
class RigCalibration:
    """Everything ``calibration.h5`` holds; ``reference`` names the reference camera."""

    cameras: dict[str, CameraCalibration] = field(default_factory=dict)
    depth: dict[str, DepthCalibration] = field(default_factory=dict)
    reference: str = "NP5"

    def ref_from_depth_camera(self, carmine: str) -> np.ndarray:
        """4x4: a point in ``carmine``'s depth (IR) frame -> reference frame."""
        return np.linalg.inv(self.depth[carmine].H_ir_from_ref)
