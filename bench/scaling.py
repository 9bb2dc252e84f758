"""Scaling benchmark: calls/s of a CPU-bound bundled method with 1 and 2 Docker replicas,
and the cold start from 0 replicas to the first answer.

The script builds (or reuses) the base images and ``brass/pointcloud_filter``'s image as
``bench/pointcloud_filter``, starts ``brass up --no-bundled`` in a temporary
``BRASS_HOME`` on 127.0.0.1 with every replica container limited to one CPU
(``BRASS_DOCKER_CPUS=1``; the runtime sets ``OMP_NUM_THREADS=1``), and loads the image.

- **Throughput.** ``remove_outliers`` (statistical outlier removal, k = 8) of an organized
  640×480 coloured cloud of a table-top scene (xyz float32 + rgb uint8: 4.6 MB binary, the
  issue's "≈4.9 MB"), sent and answered through the gateway in msgpack. With N replicas,
  2N client threads keep the queue full; after one warm-up call per replica, ``--calls``
  calls per replica are timed. The baselines, measured in the same run: the same filter
  called in this process on one thread (what one core does without Brass), and in two
  processes at once (what this machine gives two replicas at best, with whatever else runs
  on it: on a shared 2-core host that can be well under 2×).
- **Cold start.** A scaling policy (min 0, max 1, idle 1 s) lets the version scale to zero;
  once its container is gone, one small ``crop`` call is timed from the request to the
  answer (container start, Python imports, first heartbeat, the call). Repeated
  ``--cold-starts`` times; the autoscaler's own measure (wake-up to first heartbeat) is
  shown beside it.

It prints a markdown table and writes it to ``bench/results/scaling.md``
(``scaling-quick.md`` with ``--quick``). Exit status 1 when a target is missed (speed-up
≥ 1.7× with 2 replicas, cold start < 5 s). Every process and container it starts is
stopped at the end.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform as host
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from bench_procs import brass_up, free_port, wait_for

import brass

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
REF = "bench/pointcloud_filter"
SERVICE = f"{REF}@1.0.0"
K_NEIGHBORS = 8


def scene_cloud(seed: int = 0) -> brass.PointCloud:
    """A depth camera's view of a table with a few boxes on it, with sensor noise."""
    rng = np.random.default_rng(seed)
    fx = fy = 525.0
    v, u = np.mgrid[0:480, 0:640].astype(np.float32)
    depth = np.full((480, 640), 1.2, np.float32) - 0.0004 * (v - 240)  # tilted table
    for x0, y0, w, h, height in ((100, 200, 120, 90, 0.15), (330, 160, 80, 140, 0.25),
                                 (480, 260, 110, 70, 0.10)):
        depth[y0:y0 + h, x0:x0 + w] -= height
    depth += rng.normal(0, 0.003, depth.shape).astype(np.float32)
    depth[rng.random(depth.shape) < 0.01] *= 1.5  # speckle outliers
    xyz = np.stack([(u - 320) * depth / fx, (v - 240) * depth / fy, depth], axis=-1)
    rgb = rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
    return brass.PointCloud(xyz=xyz.astype(np.float32), rgb=rgb, frame="camera",
                            intrinsics=brass.CameraIntrinsics(640, 480, fx, fy, 320, 240))


def in_process_rate(cloud: brass.PointCloud, calls: int) -> float:
    """Calls/s of the filter itself on one thread (the baseline)."""
    from brass_pointcloud_filter.service import PointCloudFilter

    service = PointCloudFilter()
    service.remove_outliers(cloud, K_NEIGHBORS, 2.0, True)  # warm-up
    started = time.perf_counter()
    for _ in range(calls):
        service.remove_outliers(cloud, K_NEIGHBORS, 2.0, True)
    return calls / (time.perf_counter() - started)


def _rate_in_a_process(calls: int) -> float:
    return in_process_rate(scene_cloud(), calls)


def parallel_in_process_rate(calls: int, processes: int = 2) -> float:
    """Calls/s of ``processes`` processes filtering at once: what this machine (with
    whatever else runs on it) gives two replicas at best."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        return sum(pool.map(_rate_in_a_process, [calls] * processes))


def build_images() -> None:
    for command in ([sys.executable, str(ROOT / "docker/build_base.py")],
                    [str(Path(sys.executable).parent / "brass_build_docker"), REF,
                     str(ROOT / "services/pointcloud_filter/pointcloud_filter.docker")]):
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)


@contextmanager
def platform(home: Path) -> Iterator[tuple[str, str]]:
    env = {"BRASS_DOCKER_CPUS": "1", "BRASS_DOCKER_MEMORY": "2g",
           "BRASS_MAX_BODY_BYTES": str(64 * 1024 * 1024)}
    try:
        with brass_up(home, "--no-bundled", env=env, port=free_port(), home=home) as up:
            yield up.url, up.token
    finally:
        _remove_containers(home)


def _remove_containers(home: Path) -> None:
    from brass._docker_cli import docker_client
    from brass_registry.docker_runtime import DockerRuntimeConfig

    platform_id = DockerRuntimeConfig(home, "", None).platform_id
    for container in docker_client().containers.list(
            all=True, filters={"label": f"brass.platform={platform_id}"}):
        container.remove(force=True)


def live(client: brass.Client) -> int:
    return len(client.get_json("/v1/workers")["workers"].get(SERVICE, []))


def set_replicas(client: brass.Client, count: int) -> None:
    client.put_json(f"/v1/services/{REF}/1.0.0/replicas", {"replicas": count})
    wait_for(lambda: live(client) == count, 120, f"{count} live replica(s)")


def throughput(url: str, token: str, cloud: brass.PointCloud, replicas: int,
               calls_per_replica: int) -> tuple[float, float]:
    """Calls/s through the gateway with ``replicas`` replicas, and the median latency."""
    # Warm-up: calls at once, so every replica has served (and measured) one.
    timed(url, token, cloud, replicas, replicas)
    seconds, latencies, workers = timed(url, token, cloud, calls_per_replica * replicas,
                                        2 * replicas)
    print(f"{replicas} replica(s): calls per replica {sorted(workers.values())}",
          file=sys.stderr)
    return calls_per_replica * replicas / seconds, statistics.median(latencies)


def timed(url: str, token: str, cloud: brass.PointCloud, total: int,
          threads: int) -> tuple[float, list[float], dict[str, int]]:
    """``total`` calls from ``threads`` client threads: wall time, latencies, calls per
    replica."""
    remaining = [total]
    latencies: list[float] = []
    workers: dict[str, int] = {}
    lock = threading.Lock()

    def client() -> None:
        proxy = brass.connect(f"brass://{REF}", gateway=url, token=token, timeout_s=300)
        while True:
            with lock:
                if remaining[0] == 0:
                    return
                remaining[0] -= 1
            started = time.perf_counter()
            worker = proxy.remove_outliers.call(cloud, K_NEIGHBORS, 2.0, True).meta["worker"]
            with lock:
                latencies.append(time.perf_counter() - started)
                workers[worker] = workers.get(worker, 0) + 1

    pool = [threading.Thread(target=client) for _ in range(threads)]
    started = time.perf_counter()
    for thread in pool:
        thread.start()
    for thread in pool:
        thread.join()
    return time.perf_counter() - started, latencies, workers


def cold_starts(url: str, token: str, client: brass.Client, count: int) -> list[float]:
    client.put_json(f"/v1/services/{REF}/1.0.0/autoscale",
                    {"min_replicas": 0, "max_replicas": 1, "idle_s": 1})
    filt = brass.connect(f"brass://{REF}", gateway=url, token=token, timeout_s=120)
    small = brass.PointCloud(xyz=np.zeros((100, 3), np.float32))
    seconds = []
    for _ in range(count):
        wait_for(lambda: live(client) == 0 and client.get_json("/v1/replicas")["desired"]
                 .get(SERVICE) == 0, 120, "scale to zero")
        started = time.perf_counter()
        filt.crop(small, [-1, -1, -1], [1, 1, 1], False)
        seconds.append(time.perf_counter() - started)
    return seconds


def report(rows: list[tuple[str, str, str, str]], quick: bool) -> str:
    lines = ["| measure | value | target | result |", "|---|---|---|---|"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    table = "\n".join(lines)
    header = (f"# bench/scaling.py{' --quick' if quick else ''}\n\n"
              f"{datetime.datetime.now().isoformat(timespec='seconds')} · {host.node()} · "
              f"{os.cpu_count()} cores · Python {host.python_version()}\n\n")
    name = "scaling-quick.md" if quick else "scaling.md"
    (HERE / "results" / name).write_text(header + table + "\n")
    return table


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench/scaling.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=8, help="timed calls per replica")
    parser.add_argument("--cold-starts", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="3 calls per replica, 1 cold "
                        "start")
    args = parser.parse_args(argv)
    calls, colds = (3, 1) if args.quick else (args.calls, args.cold_starts)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    build_images()
    cloud = scene_cloud()
    baseline = in_process_rate(cloud, calls)
    baseline_two = parallel_in_process_rate(calls)
    home = Path(tempfile.mkdtemp(prefix="brass-bench-scaling-"))
    try:
        with platform(home) as (url, token), brass.Client(url, token=token) as client:
            manifest = _image_manifest()
            client.load(manifest, replicas=1)
            set_replicas(client, 1)
            one, one_p50 = throughput(url, token, cloud, 1, calls)
            set_replicas(client, 2)
            two, two_p50 = throughput(url, token, cloud, 2, calls)
            set_replicas(client, 1)
            cold = cold_starts(url, token, client, colds)
            measured = client.get_json("/v1/autoscale")["cold_start_s"].get(SERVICE)
    finally:
        shutil.rmtree(home, ignore_errors=True)
    speedup, worst_cold = two / one, max(cold)
    rows = [
        ("in-process filter, 1 thread (baseline)", f"{baseline:.2f} calls/s", "", ""),
        ("2 in-process filters at once (baseline)", f"{baseline_two:.2f} calls/s", "",
         f"{baseline_two / baseline:.2f}× of one: the machine's own speed-up now"),
        ("1 replica (cpus=1) through the gateway", f"{one:.2f} calls/s (p50 {one_p50:.2f} s)",
         "", f"{one / baseline:.0%} of baseline"),
        ("2 replicas (cpus=1 each)", f"{two:.2f} calls/s (p50 {two_p50:.2f} s)", "", ""),
        ("speed-up, 2 replicas / 1", f"{speedup:.2f}×", "≥ 1.7×",
         ("pass" if speedup >= 1.7 else "FAIL")
         + f" ({speedup / (baseline_two / baseline):.0%} of the machine's)"),
        ("cold start, 0 replicas → first answer", " / ".join(f"{s:.2f} s" for s in cold),
         "< 5 s", "pass" if worst_cold < 5 else "FAIL"),
        ("of which: wake-up → first heartbeat (autoscaler)",
         f"{measured:.2f} s (last)" if measured else "n/a", "", ""),
    ]
    print(report(rows, args.quick))
    return 0 if speedup >= 1.7 and worst_cold < 5 else 1


def _image_manifest() -> Any:
    from brass._docker_cli import image_manifest_for

    return image_manifest_for(brass.ServiceRef.parse(REF), None, "1.0.0")


if __name__ == "__main__":
    raise SystemExit(main())
