"""The compiled example: a Brass service whose algorithm is a C program in the image
(``convex_hull.c``); this wrapper only moves arrays in and out of it.

Any language works the same way: build the program in the Dockerfile, call it from a
method. The image ships the binary and this module's bytecode, not the C or Python source.
"""

from __future__ import annotations

import os
import subprocess

import numpy as np

from brass import Float, InternalError, Matrix, Service, ValidationError, input, output

BINARY = os.environ.get("BRASS_CONVEX_HULL", "/opt/service/bin/convex_hull")


class ConvexHull(Service):
    """The convex hull of points in the plane (Andrew's monotone chain, in C)."""

    version = "1.0.0"

    @input(Matrix, "points", "N×2 points in the plane")
    @output(Matrix, "hull", "the hull's vertices, counter-clockwise")
    @output(Float, "area", "the hull's area")
    def hull(self, points: np.ndarray) -> tuple[np.ndarray, float]:
        """Run the compiled program on the points."""
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValidationError(f"input 'points': expected N×2, got shape {points.shape}")
        done = subprocess.run([BINARY], input=np.ascontiguousarray(points, "<f8").tobytes(),
                              capture_output=True, timeout=60)
        if done.returncode != 0:
            raise InternalError(f"{BINARY} exited with status {done.returncode}: "
                                f"{done.stderr.decode(errors='replace')[:300]}")
        values = np.frombuffer(done.stdout, "<f8")
        return values[1:].reshape(-1, 2).copy(), float(values[0])
