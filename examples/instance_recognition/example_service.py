"""The implementer example of the source (ch. 6), as written there; only ``MyDetector``
is ours. It stands in for the real detector of ``services/recognition``: it reads each
object's model file from the mapped dataset and reports the objects whose reference points
it finds in the cloud, at their centroid."""

from pathlib import Path

import numpy as np

from brass import *


class MyDetector:
    """Each ``objects/<label>.npy`` holds points of one object; an object is present when
    most of its points have a scene point within 1 cm."""

    def __init__(self, path):
        self.models = {p.stem: np.load(p) for p in sorted(Path(path).glob("*.npy"))}

    def detect_objects(self, point_cloud):
        scene = point_cloud.xyz.reshape(-1, 3)
        scene = scene[np.isfinite(scene).all(axis=1)]
        poses, labels = [], []
        for label, model in self.models.items():
            distances = np.linalg.norm(model[:, None, :] - scene[None, :, :], axis=2).min(axis=1)
            if np.mean(distances < 0.01) > 0.8:
                poses.append(Pose(position=model.mean(axis=0), frame=point_cloud.frame))
                labels.append(label)
        return poses, labels


@data_resource('candidate_objects', type='binary')
class InstanceRecognition(Service):
    @startup
    def initialize_detector(self):
        objects = self.data_resources['candidate_objects']
        path = objects.get_file_path_for('/objects')
        self.detector = MyDetector(path)

    @input(PointCloud, 'point_cloud')
    @output(Pose[...], 'poses')
    @output(String[...], 'labels')
    def detect_objects(self, **inputs):
        poses, labels = self.detector.detect_objects(inputs['point_cloud'])
        return poses, labels
