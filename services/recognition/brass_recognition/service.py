"""The Brass wrapper, written as the source's implementer example (Chapter 6):
``detect_objects(point_cloud)`` answers the ``poses`` (object in the cloud's camera frame)
and ``labels`` of the known objects on the table; the object models come from the mapped
``candidate_objects`` dataset, whose ``objects/`` folder is a model library (FORMAT.md);
detection uses the library's calibrated thresholds where it has them (``calibrate``).

Bad input and a bad model dataset become ``ValidationError`` (422) naming the input or the
file of the dataset; a scene without objects answers two empty lists.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from brass import (
    PointCloud,
    Pose,
    Service,
    String,
    ValidationError,
    data_resource,
    input,
    output,
    startup,
)

from .errors import ModelLibraryError, RecognitionInputError
from .geometry import rotation_quaternion
from .model import ModelLibrary
from .recognizer import Recognizer


@contextmanager
def _as_validation_errors(local_root: str = "", shown_root: str = "") -> Iterator[None]:
    try:
        yield
    except (RecognitionInputError, ModelLibraryError) as exc:
        message = str(exc)
        if local_root:
            message = message.replace(local_root, shown_root)
        raise ValidationError(message) from None


@data_resource('candidate_objects', type='binary',
               doc="a model library (objects/, see brass_recognition/FORMAT.md)")
class InstanceRecognition(Service):
    """Which known object instances are on the table, with their 6-DoF poses."""

    version = "1.0.0"

    @startup
    def initialize_detector(self):
        objects = self.data_resources['candidate_objects']
        path = objects.get_file_path_for('/objects')
        with _as_validation_errors(path, "candidate_objects:/objects"):
            self.detector = Recognizer(ModelLibrary.load(path))

    @input(PointCloud, 'point_cloud')
    @output(Pose[...], 'poses')
    @output(String[...], 'labels')
    def detect_objects(self, **inputs):
        """Detect the library's objects in an organized colour cloud with intrinsics (and,
        optionally, a gravity vector in the cloud's frame)."""
        cloud = inputs['point_cloud']
        with _as_validation_errors():
            detections = self.detector.detect(cloud)
        poses = [Pose(position=d.pose[:3, 3], orientation=rotation_quaternion(d.pose[:3, :3]),
                      frame=cloud.frame) for d in detections]
        labels = [d.label for d in detections]
        return poses, labels
