"""brass/scanner_control: the BigBIRD turntable scanner of chapter 4 of the source.

Device interfaces (``devices``) with a simulated rig behind them (``sim``), the capture
schedule and its timing report (``capture``, ``timing``, on a ``clock``), joint calibration
(``calibration``), model generation (``model``: depth filtering, plane equalisation,
segmentation, Poisson, masks) and the BigBIRD/YCB layout (``layout``, ``formats``).
"""

from .calibration import CalibrationResult, calibrate
from .calibration_capture import capture_calibration
from .calibration_model import CameraCalibration, DepthCalibration, RigCalibration
from .capture import scan
from .chessboard import Board, find_corners
from .clock import VirtualClock, WallClock
from .depth_filter import DiscontinuityRule, FilterPreset, discontinuity_mask, filter_depth
from .devices import Lights, RGBCamera, RGBDCamera, Rig, Turntable
from .errors import (
    ChessboardNotFoundError,
    DeviceError,
    LayoutError,
    MissingViewError,
    PartialScanError,
    ScanInputError,
    ScannerError,
)
from .layout import ObjectReader, ObjectWriter, TablePose
from .model import ModelParams, ModelResult, build_model
from .plane_equalize import plane_equalize
from .store import LocalFolder, ResourceFolder
from .timing import DeviceTimings, TimingReport, critical_path

__all__ = [
    "Board",
    "CalibrationResult",
    "CameraCalibration",
    "ChessboardNotFoundError",
    "DepthCalibration",
    "DeviceError",
    "DeviceTimings",
    "DiscontinuityRule",
    "FilterPreset",
    "LayoutError",
    "Lights",
    "LocalFolder",
    "MissingViewError",
    "ModelParams",
    "ModelResult",
    "ObjectReader",
    "ObjectWriter",
    "PartialScanError",
    "RGBCamera",
    "RGBDCamera",
    "ResourceFolder",
    "Rig",
    "RigCalibration",
    "ScanInputError",
    "ScannerError",
    "TablePose",
    "TimingReport",
    "Turntable",
    "VirtualClock",
    "WallClock",
    "build_model",
    "calibrate",
    "capture_calibration",
    "critical_path",
    "discontinuity_mask",
    "filter_depth",
    "find_corners",
    "plane_equalize",
    "scan",
]
