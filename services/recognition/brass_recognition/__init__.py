"""brass/instance_recognition: which known object instances are on a table, and where.

Chapter 2 of the source (Tang et al. 2012, Xie et al. 2013): dense SIFT, colour and shape
feature models registered to a mesh of each object, RANSAC pose estimation, pose-based
verification and multimodal blending. The on-disk model format is in FORMAT.md.
"""

from .config import DetectionConfig, FeatureConfig, TrainingConfig
from .errors import ModelLibraryError, RecognitionInputError
from .model import Blending, Calibration, FeatureModel, ModelLibrary, ObjectModel
from .recognizer import Detection, Recognizer
from .timing import StepTimes
from .training import Timings, train_library, train_object
from .views import Camera, TrainingView

__all__ = [
    "Blending",
    "Calibration",
    "Camera",
    "Detection",
    "DetectionConfig",
    "FeatureConfig",
    "FeatureModel",
    "ModelLibrary",
    "ModelLibraryError",
    "ObjectModel",
    "RecognitionInputError",
    "Recognizer",
    "StepTimes",
    "Timings",
    "TrainingConfig",
    "TrainingView",
    "train_library",
    "train_object",
]
