"""The quickstart of the README: start the embedded platform if it is not running, call the
bundled point cloud filter on a synthetic organized cloud, print the result.

Run with `make run` (or `.venv/bin/python examples/quickstart.py`); stop the platform with
`.venv/bin/brass down`.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np

import brass
from brass._config import BrassHome


def ensure_platform(home: BrassHome, timeout_s: float = 60.0) -> str:
    url = home.read(home.url_file)
    if url and _ready(url):
        return url
    home.logs.mkdir(parents=True, exist_ok=True)
    with open(home.logs / "brass-up.log", "ab") as log:
        subprocess.Popen([str(Path(sys.executable).with_name("brass")), "up"], stdout=log,
                         stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        url = home.read(home.url_file)
        if url and _ready(url) and _has_worker(url, home):
            return url
        time.sleep(0.2)
    raise SystemExit(f"brass up did not become ready in {timeout_s:g} s; see "
                     f"{home.logs / 'brass-up.log'}")


def _ready(url: str) -> bool:
    try:
        return httpx.get(f"{url}/readyz", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def _has_worker(url: str, home: BrassHome) -> bool:
    token = home.read(home.token_file)
    response = httpx.get(f"{url}/v1/workers", headers={"authorization": f"Bearer {token}"})
    return bool(response.status_code == 200 and response.json()["workers"].get(
        "brass/pointcloud_filter@1.0.0"))


def tabletop_cloud(height: int = 120, width: int = 160) -> brass.PointCloud:
    """An organized cloud of a table at 1 m with a box on it, seen from above."""
    fx = fy = 140.0
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    depth = np.full((height, width), 1.0, np.float32)
    depth[40:80, 60:100] = 0.85  # the box
    x = (u - width / 2) / fx * depth
    y = (v - height / 2) / fy * depth
    xyz = np.dstack([x, y, depth]).astype(np.float32)
    rgb = np.zeros((height, width, 3), np.uint8)
    rgb[..., 1] = 160
    rgb[40:80, 60:100] = (200, 40, 40)
    intrinsics = brass.CameraIntrinsics(width, height, fx, fy, width / 2, height / 2)
    return brass.PointCloud(xyz=xyz, rgb=rgb, intrinsics=intrinsics, frame="camera")


def main() -> None:
    home = BrassHome.from_env()
    url = ensure_platform(home)
    service = brass.connect("brass://brass/pointcloud_filter", gateway=url)
    cloud = tabletop_cloud()
    started = time.perf_counter()
    filtered, removed = service.crop(cloud, box_min=[-1, -1, 0.5], box_max=[1, 1, 0.95],
                                     organized=True)
    elapsed_ms = (time.perf_counter() - started) * 1000
    kept = int(np.isfinite(filtered.xyz).all(axis=-1).sum())
    print(f"Brass is running at {url}")
    print(f"called brass/pointcloud_filter.crop on a {cloud.shape[0]}x{cloud.shape[1]} "
          f"organized cloud in {elapsed_ms:.1f} ms:")
    print(f"  kept {kept} points above the table (the box), removed {removed}; "
          f"output stays organized: {filtered.organized}, shape {filtered.shape}")
    print("stop the platform with: .venv/bin/brass down")


if __name__ == "__main__":
    main()
