"""What training and detection read: labelled training views and scene clouds as arrays.

The object frame is the frame the training views' camera poses are given in (the turntable
frame), so a detection's pose is the object model's pose in the scene camera's frame.
Camera frames follow OpenCV: x right, y down, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .errors import RecognitionInputError


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics of a ``width`` x ``height`` image."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_any(cls, intrinsics: object) -> Camera:
        """From anything with ``fx, fy, cx, cy, width, height`` (brass.CameraIntrinsics,
        brass_datasets.render.Intrinsics)."""
        try:
            return cls(float(intrinsics.fx), float(intrinsics.fy),  # type: ignore[attr-defined]
                       float(intrinsics.cx), float(intrinsics.cy),  # type: ignore[attr-defined]
                       int(intrinsics.width), int(intrinsics.height))  # type: ignore[attr-defined]
        except AttributeError as exc:
            raise RecognitionInputError(
                f"intrinsics: expected fx, fy, cx, cy, width and height, got "
                f"{type(intrinsics).__name__}") from exc

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (u, v) of camera-frame points (N, 3)."""
        z = points[:, 2]
        return np.stack([self.fx * points[:, 0] / z + self.cx,
                         self.fy * points[:, 1] / z + self.cy], axis=1)


class IntrinsicsLike(Protocol):
    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...


class ViewLike(Protocol):
    """What training reads from a view (``TrainingView`` here, or the benchmark's views)."""

    @property
    def rgb(self) -> np.ndarray: ...
    @property
    def xyz(self) -> np.ndarray: ...
    @property
    def camera(self) -> IntrinsicsLike: ...
    @property
    def object_from_camera(self) -> np.ndarray: ...


@dataclass(frozen=True)
class TrainingView:
    """One labelled view of a single object: colour image, organized cloud in the camera
    frame (NaN where there is no depth), intrinsics and the camera pose in the object frame
    (``object_from_camera``, 4x4)."""

    rgb: np.ndarray
    xyz: np.ndarray
    camera: Camera
    object_from_camera: np.ndarray

    def __post_init__(self) -> None:
        check_organized(self.xyz, self.rgb, "training view")
        if (self.camera.height, self.camera.width) != self.xyz.shape[:2]:
            raise RecognitionInputError(
                f"training view: intrinsics are {self.camera.width}x{self.camera.height} but "
                f"the cloud is {self.xyz.shape[1]}x{self.xyz.shape[0]}")
        pose = np.asarray(self.object_from_camera, dtype=np.float64)
        if pose.shape != (4, 4):
            raise RecognitionInputError(
                f"training view: object_from_camera must be 4x4, got {pose.shape}")
        object.__setattr__(self, "object_from_camera", pose)


def check_organized(xyz: np.ndarray, rgb: np.ndarray | None, where: str) -> None:
    """An organized H x W x 3 cloud with a colour image of the same size."""
    if xyz.ndim != 3 or xyz.shape[2] != 3:
        raise RecognitionInputError(
            f"{where}: expected an organized cloud (H x W x 3), got an unorganized one of "
            f"shape {tuple(xyz.shape)}")
    if rgb is None:
        raise RecognitionInputError(f"{where}: expected a colour image (rgb), got none")
    if rgb.shape != xyz.shape or rgb.dtype != np.uint8:
        raise RecognitionInputError(
            f"{where}: the colour image is {tuple(rgb.shape)} {rgb.dtype} but the cloud is "
            f"{tuple(xyz.shape[:2])}: expected uint8 H x W x 3 of the same size")
