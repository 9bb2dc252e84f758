"""The second step of the pipeline benchmark: reports the objects whose points it finds in a
cloud (stands for a recognition service; what matters here is where the cloud travels)."""

from __future__ import annotations

import numpy as np

from brass import Int, PointCloud, Service, input, output


class CountPoints(Service):
    version = "1.0.0"

    @input(PointCloud, "point_cloud")
    @output(Int, "valid_points")
    def count(self, point_cloud: PointCloud) -> int:
        return int(np.isfinite(point_cloud.xyz).all(axis=-1).sum())
