"""ROS conversion benchmark (issue 11): a 640×480 organized PointCloud2 to a Brass
``PointCloud`` and back, against a plain numpy structured-array view of the same buffer,
measured in one run.

The message has the layout PCL's ``PointXYZRGB`` gives depth cameras (openni2, realsense):
32-byte points with x, y, z at 0, 4, 8 and packed float ``rgb`` at 16, the rest padding;
9.8 MB of points, some NaN. Both sides produce the same arrays (checked): xyz as a float32
H×W×3 array and rgb as uint8 H×W×3, and back a buffer of the same points.

* **baseline**: the code a user who knows the layout writes by hand: ``np.frombuffer`` with
  a fixed structured dtype, ``structured_to_unstructured`` for xyz and a byte view for rgb;
  back, fill a structured array field by field. No checks.
* **Brass**: ``point_cloud_from_ros`` (checks the layout against the data, builds the view
  from the declared fields, copies) and ``point_cloud_to_ros`` (packs the compact layout).

Each case is the median of ``--repeat`` runs (after a warm-up). The target is Brass within
2× of the baseline in each direction. Also shown, for scale: rosbags' CDR (de)serialisation
of the same message. Prints a markdown table, writes it to ``bench/results/ros.md`` and
exits 1 when a target is missed. No network, no processes.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib import recfunctions

from brass import PointCloud
from brass.ros import RosFormat, point_cloud_from_ros, point_cloud_to_ros, serialize
from brass.ros._messages import build, deserialize, header

HEIGHT, WIDTH = 480, 640
TARGET = 2.0
RESULTS = Path(__file__).parent / "results" / "ros.md"
PCL_XYZRGB = np.dtype({"names": ["x", "y", "z", "rgb"], "formats": ["<f4", "<f4", "<f4", "<f4"],
                       "offsets": [0, 4, 8, 16], "itemsize": 32})


def camera_message() -> tuple[Any, np.ndarray, np.ndarray]:
    """A PointXYZRGB-layout PointCloud2 and the xyz and rgb it holds."""
    rng = np.random.default_rng(0)
    xyz = rng.uniform(-1, 1, (HEIGHT, WIDTH, 3)).astype(np.float32)
    xyz[rng.random((HEIGHT, WIDTH)) < 0.1] = np.nan  # holes where depth is missing
    rgb = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    points = np.zeros((HEIGHT, WIDTH), dtype=PCL_XYZRGB)
    for i, axis in enumerate("xyz"):
        points[axis] = xyz[..., i]
    words = (rgb[..., 0].astype(np.uint32) << 16) | (rgb[..., 1].astype(np.uint32) << 8) | \
        rgb[..., 2]
    points["rgb"] = words.view(np.float32)
    fmt = RosFormat.CDR
    fields = [build(fmt, "sensor_msgs/msg/PointField", name=n, offset=o, datatype=7, count=1)
              for n, o in (("x", 0), ("y", 4), ("z", 8), ("rgb", 16))]
    message = build(fmt, "sensor_msgs/msg/PointCloud2", header=header(fmt, "camera", 0),
                    height=HEIGHT, width=WIDTH, fields=fields, is_bigendian=False,
                    point_step=32, row_step=32 * WIDTH, data=points.view(np.uint8).reshape(-1),
                    is_dense=False)
    return message, xyz, rgb


# the same points, with the packed colour seen as its four little-endian bytes B, G, R, A
PCL_XYZRGB_BYTES = np.dtype({"names": ["x", "y", "z", "rgb"],
                             "formats": ["<f4", "<f4", "<f4", ("u1", 4)],
                             "offsets": [0, 4, 8, 16], "itemsize": 32})


def baseline_from(message: Any) -> tuple[np.ndarray, np.ndarray]:
    view = np.frombuffer(message.data, dtype=PCL_XYZRGB_BYTES).reshape(HEIGHT, WIDTH)
    xyz = recfunctions.structured_to_unstructured(view[["x", "y", "z"]], dtype=np.float32,
                                                  copy=True)
    rgb = view["rgb"][..., [2, 1, 0]]
    return xyz, rgb


def baseline_to(xyz: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    points = np.empty((HEIGHT, WIDTH), dtype=np.dtype(
        {"names": ["x", "y", "z", "rgb"], "formats": ["<f4", "<f4", "<f4", "<u4"],
         "offsets": [0, 4, 8, 12], "itemsize": 16}))
    points["x"], points["y"], points["z"] = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    points["rgb"] = (rgb[..., 0].astype(np.uint32) << 16) | \
        (rgb[..., 1].astype(np.uint32) << 8) | rgb[..., 2]
    return points.view(np.uint8).reshape(-1)


def median_ms(run: Callable[[], Any], repeat: int) -> float:
    run()  # warm-up (and numpy's first-call costs)
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        run()
        times.append(time.perf_counter() - started)
    return statistics.median(times) * 1000


def measure(repeat: int) -> list[tuple[str, float, float | None]]:
    message, xyz, rgb = camera_message()
    cloud = point_cloud_from_ros(message)
    base_xyz, base_rgb = baseline_from(message)
    assert np.array_equal(cloud.xyz, xyz, equal_nan=True) and np.array_equal(cloud.rgb, rgb)
    assert np.array_equal(base_xyz, xyz, equal_nan=True) and np.array_equal(base_rgb, rgb)
    written = point_cloud_to_ros(cloud)
    assert np.array_equal(written.data, baseline_to(xyz, rgb))  # the same 16-byte points
    assert point_cloud_from_ros(written) == PointCloud(xyz=xyz, rgb=rgb, frame="camera")
    raw = serialize(message, RosFormat.CDR)
    return [
        ("PointCloud2 → PointCloud", median_ms(lambda: point_cloud_from_ros(message), repeat),
         median_ms(lambda: baseline_from(message), repeat)),
        ("PointCloud → PointCloud2", median_ms(lambda: point_cloud_to_ros(cloud), repeat),
         median_ms(lambda: baseline_to(xyz, rgb), repeat)),
        ("round trip", median_ms(lambda: point_cloud_to_ros(point_cloud_from_ros(message)),
                                 repeat),
         median_ms(lambda: baseline_to(*baseline_from(message)), repeat)),
        ("(rosbags) CDR bytes → message", median_ms(
            lambda: deserialize(raw, "sensor_msgs/msg/PointCloud2", RosFormat.CDR, "x"),
            repeat), None),
        ("(rosbags) message → CDR bytes", median_ms(
            lambda: serialize(message, RosFormat.CDR), repeat), None),
    ]


def table(rows: list[tuple[str, float, float | None]]) -> tuple[str, bool]:
    lines = ["| 640×480 organized, xyz + rgb | Brass (ms) | numpy view (ms) | ratio | target | "
             "result |", "|---|---:|---:|---:|---:|---|"]
    ok = True
    for name, brass_ms, base_ms in rows:
        if base_ms is None:
            lines.append(f"| {name} | {brass_ms:.2f} | | | | for scale |")
            continue
        ratio = brass_ms / base_ms
        passed = ratio <= TARGET
        ok &= passed
        lines.append(f"| {name} | {brass_ms:.2f} | {base_ms:.2f} | {ratio:.2f}× | "
                     f"≤ {TARGET:g}× | {'pass' if passed else 'FAIL'} |")
    return "\n".join(lines), ok


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=30)
    args = parser.parse_args()
    text, ok = table(measure(args.repeat))
    print(text)
    versions = ", ".join(f"{p} {importlib.metadata.version(p)}" for p in ("numpy", "rosbags"))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        f"# `bench/ros.py`\n\n{datetime.date.today()}, {platform.machine()}, "
        f"{platform.python_version()}, {versions}; median of {args.repeat} runs.\n\n{text}\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
