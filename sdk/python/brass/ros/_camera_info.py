"""``sensor_msgs/CameraInfo`` ↔ ``CameraIntrinsics``.

``CameraIntrinsics`` is a pinhole camera without skew: fx, fy, cx, cy from ``K`` (row-major
3×3) and distortion coefficients in OpenCV's order, which is ROS's ``plumb_bob`` (k1, k2, t1,
t2, k3) and, with k4, k5, k6 after it, ``rational_polynomial``. A ``K`` with skew or not of
the form [fx 0 cx; 0 fy cy; 0 0 1] (all zeros: an uncalibrated camera), or another distortion
model, is a ``ValidationError`` naming the field. ``R``, ``P``, binning and the region of
interest are not carried: written messages have R = I and P = [K | 0], as for a monocular
camera.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._exceptions import ValidationError
from .._types import CameraIntrinsics
from ._messages import RosFormat, build, header

CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
_MODELS = {"plumb_bob": (0, 1, 2, 3, 4, 5), "rational_polynomial": (8,), "": (0,)}


def _matrix_field(message: Any, name: str) -> np.ndarray:
    """``k`` (ROS 2) or ``K`` (ROS 1)."""
    value = getattr(message, name.lower(), None)
    if value is None:
        value = getattr(message, name.upper())
    return np.asarray(value, dtype=np.float64).reshape(-1)


def intrinsics_from_ros(message: Any, where: str = "CameraInfo") -> CameraIntrinsics:
    """The ``CameraIntrinsics`` of a CameraInfo message (rosbags' or rclpy's, either family)."""
    k = _matrix_field(message, "K")
    if k.size != 9:
        raise ValidationError(f"{where}.K: expected 9 numbers, got {k.size}")
    off_pinhole = {1: "skew K[1]", 3: "K[3]", 6: "K[6]", 7: "K[7]"}
    for index, name in off_pinhole.items():
        if k[index] != 0:
            raise ValidationError(f"{where}.K: {name} is {k[index]:g}; CameraIntrinsics is a "
                                  "pinhole camera [fx 0 cx; 0 fy cy; 0 0 1]")
    if k[8] != 1 or not (k[0] > 0 and k[4] > 0):
        raise ValidationError(f"{where}.K: fx = {k[0]:g}, fy = {k[4]:g}, K[8] = {k[8]:g}; "
                              "expected positive focal lengths and K[8] = 1 (is the camera "
                              "calibrated?)")
    distortion = _matrix_field(message, "D")
    model = str(message.distortion_model)
    if model not in _MODELS or distortion.size not in _MODELS[model]:
        raise ValidationError(f"{where}.distortion_model: {model!r} with {distortion.size} "
                              "coefficients is not supported; expected plumb_bob (up to 5) or "
                              "rational_polynomial (8)")
    try:
        return CameraIntrinsics(width=int(message.width), height=int(message.height),
                                fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5]),
                                distortion=tuple(distortion.tolist()))
    except ValidationError as exc:
        raise ValidationError(f"{where}: {exc.message}") from None


def intrinsics_to_ros(intrinsics: CameraIntrinsics, fmt: RosFormat = RosFormat.CDR, *,
                      frame: str = "", stamp_ns: int = 0) -> Any:
    """A CameraInfo message of ``intrinsics`` (R = I, P = [K | 0], no binning or ROI)."""
    count = len(intrinsics.distortion)
    if count not in (0, 1, 2, 3, 4, 5, 8):
        raise ValidationError(f"intrinsics.distortion: {count} coefficients fit neither "
                              "plumb_bob (up to 5) nor rational_polynomial (8)")
    k = intrinsics.matrix()
    p = np.hstack([k, np.zeros((3, 1))])
    fields: dict[str, Any] = {
        "D": np.asarray(intrinsics.distortion, dtype=np.float64), "K": k.reshape(-1),
        "R": np.eye(3).reshape(-1), "P": p.reshape(-1)}
    if fmt is RosFormat.CDR:
        fields = {name.lower(): value for name, value in fields.items()}
    roi = build(fmt, "sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0,
                width=0, do_rectify=False)
    return build(fmt, CAMERA_INFO, header=header(fmt, frame, stamp_ns),
                 height=intrinsics.height, width=intrinsics.width,
                 distortion_model="rational_polynomial" if count == 8 else "plumb_bob",
                 binning_x=0, binning_y=0, roi=roi, **fields)
