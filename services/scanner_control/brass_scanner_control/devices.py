"""The driver interfaces of the rig (Section 4.1): a turntable, lights, high-resolution RGB
cameras (Canon T3) and RGB-D sensors (Carmine) whose IR emitter can be switched without
stopping the depth stream. A real driver implements these; the simulated rig in
``brass_scanner_control.sim`` is one implementation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from .clock import Clock


class Turntable(ABC):
    """The glass turntable of the Ortery PhotoBench."""

    @abstractmethod
    def start(self) -> None: ...

    @abstractmethod
    def rotate_to(self, angle_deg: float) -> None:
        """Turn to an absolute angle (the hardware moves in 0.5 degree units)."""

    @property
    @abstractmethod
    def angle_deg(self) -> float: ...


class Lights(ABC):
    """The PhotoBench's LED panels (bottom, back, front corners, back corners)."""

    @abstractmethod
    def set(self, on: bool) -> None: ...


class RGBCamera(ABC):
    """A high-resolution colour camera."""

    name: str

    @abstractmethod
    def capture(self) -> np.ndarray:
        """An (H, W, 3) uint8 RGB image."""


class RGBDCamera(ABC):
    """A Kinect-style sensor: colour stream, depth stream, IR camera and IR emitter."""

    name: str

    @abstractmethod
    def start_streams(self) -> None: ...

    @abstractmethod
    def stop_streams(self) -> None: ...

    @abstractmethod
    def ir_emitter(self, on: bool) -> None:
        """Switch the IR projector while the depth stream stays open."""

    @abstractmethod
    def capture_color(self) -> np.ndarray:
        """An (H, W, 3) uint8 RGB image."""

    @abstractmethod
    def capture_depth(self) -> np.ndarray:
        """An (H, W) uint16 depth map in units of 100 micrometres, 0 where missing."""

    @abstractmethod
    def capture_ir(self) -> np.ndarray:
        """An (H, W) uint8 IR image (taken with the emitter off, under external IR light)."""


@dataclass
class Rig:
    """The devices of one scanner and the clock their latencies run on. ``carmines[-1]``
    is the reference camera (the overhead Carmine, NP5)."""

    turntable: Turntable
    lights: Lights
    canons: list[RGBCamera]
    carmines: list[RGBDCamera]
    clock: Clock
