"""The service that ``bench/gateway.py`` loads into Brass: it returns what it is given.
Workers import it by module path, so the benchmark puts ``bench/`` on their PYTHONPATH."""

from __future__ import annotations

from typing import Any

from brass import Json, PointCloud, Service, input, output


class Echo(Service):
    """Returns its input unchanged."""

    version = "1.0.0"

    @input(Json, "value")
    @output(Json, "value")
    def echo(self, value: Any) -> Any:
        return value

    @input(PointCloud, "point_cloud")
    @output(PointCloud, "point_cloud")
    def echo_cloud(self, point_cloud: PointCloud) -> PointCloud:
        return point_cloud
