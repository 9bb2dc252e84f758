"""Server-side pipelines against the client doing the calls itself.

A 640×480 organized colour cloud (≈4.6 MB binary) goes through ``brass/pointcloud_filter``
(crop, organized) and then a second service that counts the remaining points. Measured in
one run, over loopback and over an emulated robot link (50 Mbit/s, 20 ms RTT; ``link.py``):
end-to-end p50 of the registered pipeline vs the client making both calls, and the bytes
the client sends and receives per run (target: the cloud crosses the client's link once,
and the pipeline is ≥ 1.5× faster on the link). A second pipeline with two independent
steps shows their overlap in the gateway's step trace.

    .venv/bin/python bench/pipeline.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_pipeline_services import CountPoints  # noqa: E402
from bench_procs import brass_up, get_ok, wait_for  # noqa: E402
from link import LinkEmulator  # noqa: E402

import brass  # noqa: E402
from brass import Pipeline, PointCloud  # noqa: E402

BOX = {"box_min": [-2.0, -2.0, 0.5], "box_max": [2.0, 2.0, 1.5], "organized": True}


@contextmanager
def platform(tmp: Path) -> Iterator[tuple[str, str]]:
    with brass_up(tmp) as up:
        with brass.Client(up.url, token=up.token) as client:
            client.load(brass.build_manifest(CountPoints, "bench", "count"), replicas=1)
            client.load_pipeline(filter_then_count())
            client.load_pipeline(two_filters())
        wait_for(lambda: (r := get_ok(f"{up.url}/v1/workers", headers=up.auth)) and
                 {"bench/count@1.0.0", "brass/pointcloud_filter@1.0.0"}
                 <= set(r.json()["workers"]), 60, "the workers")
        yield up.url, up.token


def filter_then_count() -> brass.PipelineSpec:
    p = Pipeline("bench/filter_then_count", "1.0.0")
    cloud = p.input("point_cloud", PointCloud)
    kept = p.step("filter", "brass/pointcloud_filter@1", "crop", point_cloud=cloud,
                  **{k: p.const(v) for k, v in BOX.items()})
    counted = p.step("count", "bench/count", "count", point_cloud=kept["point_cloud"])
    p.output("valid_points", counted["valid_points"])
    return p.spec()


def two_filters() -> brass.PipelineSpec:
    p = Pipeline("bench/two_filters", "1.0.0")
    cloud = p.input("point_cloud", PointCloud)
    a = p.step("crop", "brass/pointcloud_filter@1", "crop", point_cloud=cloud,
               **{k: p.const(v) for k, v in BOX.items()})
    b = p.step("voxels", "brass/pointcloud_filter@1", "voxel_downsample", point_cloud=cloud,
               voxel_size=p.const(0.05))
    p.output("removed", a["removed"])
    p.output("voxels", b["point_cloud"])
    return p.spec()


def scene() -> PointCloud:
    rng = np.random.default_rng(0)
    xyz = rng.uniform([-1, -1, 0.2], [1, 1, 1.2], size=(480, 640, 3)).astype(np.float32)
    rgb = rng.integers(0, 255, size=(480, 640, 3), dtype=np.uint8)
    return PointCloud(xyz=xyz, rgb=rgb)


def timed(fn: object, runs: int) -> list[float]:
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - started)
    return times


def measure(url: str, token: str, cloud: PointCloud, runs: int,
            link: LinkEmulator | None) -> dict[str, float]:
    pipeline = brass.connect("brass://bench/filter_then_count", gateway=url, token=token)
    filters = brass.connect("brass://brass/pointcloud_filter", gateway=url, token=token)
    counter = brass.connect("brass://bench/count", gateway=url, token=token)

    def by_client() -> int:
        kept, _ = filters.crop(cloud, **BOX)
        return int(counter.count(kept))

    assert pipeline.run(cloud) == by_client()  # same answer both ways
    out: dict[str, float] = {}
    for name, fn in (("pipeline", lambda: pipeline.run(cloud)), ("client", by_client)):
        fn()  # warm
        if link:
            link.reset_counts()
        out[name] = statistics.median(timed(fn, runs)) * 1000
        if link:
            out[f"{name}_up"] = link.up.bytes / runs
            out[f"{name}_down"] = link.down.bytes / runs
    return out


def trace(url: str, token: str, cloud: PointCloud) -> list[tuple[str, float, float]]:
    service = brass.connect("brass://bench/two_filters", gateway=url, token=token)
    service.run(cloud)
    steps = service.run.call(cloud).meta["steps"]
    return sorted((name, s["start_ms"], s["duration_ms"]) for name, s in steps.items())


def report(loop: dict[str, float], link: dict[str, float], cloud_bytes: int,
           steps: list[tuple[str, float, float]], args: argparse.Namespace) -> str:
    speedup_loop = loop["client"] / loop["pipeline"]
    speedup_link = link["client"] / link["pipeline"]
    once = link["pipeline_up"] < 1.2 * cloud_bytes and link["pipeline_down"] < 0.1 * cloud_bytes
    overlap = len(steps) == 2 and steps[1][1] < steps[0][1] + steps[0][2]
    mb = 1e6
    rows = [
        "| case | client does both calls | pipeline | speed-up | target | result |",
        "| --- | ---: | ---: | ---: | --- | --- |",
        f"| loopback p50 | {loop['client']:.1f} ms | {loop['pipeline']:.1f} ms | "
        f"{speedup_loop:.2f}× | | |",
        f"| emulated link ({args.mbit:g} Mbit/s, {args.rtt:g} ms RTT) p50 | "
        f"{link['client']:.1f} ms | {link['pipeline']:.1f} ms | {speedup_link:.2f}× | ≥ 1.5× |"
        f" {'pass' if speedup_link >= 1.5 else '**FAIL**'} |",
        f"| bytes sent by the client per run | {link['client_up'] / mb:.2f} MB | "
        f"{link['pipeline_up'] / mb:.2f} MB | | cloud ({cloud_bytes / mb:.2f} MB) once | "
        f"{'pass' if once else '**FAIL**'} |",
        f"| bytes received by the client per run | {link['client_down'] / mb:.2f} MB | "
        f"{link['pipeline_down'] / mb:.3f} MB | | | |",
        "",
        "Independent steps of `bench/two_filters` (gateway trace):",
        "",
        "| step | start (ms) | duration (ms) |",
        "| --- | ---: | ---: |",
        *(f"| {name} | {start:.1f} | {dur:.1f} |" for name, start, dur in steps),
        "",
        f"Steps overlap in time: {'yes' if overlap else '**no**'}.",
    ]
    return "\n".join(rows)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer runs")
    parser.add_argument("--mbit", type=float, default=50.0, help="link rate (Mbit/s)")
    parser.add_argument("--rtt", type=float, default=20.0, help="link round trip (ms)")
    args = parser.parse_args()
    runs = 3 if args.quick else 10
    cloud = scene()
    cloud_bytes = cloud.xyz.nbytes + cloud.rgb.nbytes
    with tempfile.TemporaryDirectory(prefix="brass-bench-") as tmp, platform(Path(tmp)) as (
            url, token):
        port = int(url.rsplit(":", 1)[1])
        print("loopback ...", file=sys.stderr)
        loop = measure(url, token, cloud, runs, None)
        with LinkEmulator(port, args.mbit, args.rtt) as emulated:
            print(f"emulated link {args.mbit:g} Mbit/s, {args.rtt:g} ms RTT ...",
                  file=sys.stderr)
            link = measure(emulated.url, token, cloud, runs, emulated)
        steps = trace(url, token, cloud)
    table = report(loop, link, cloud_bytes, steps, args)
    print(table)
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    out = HERE / "results" / ("pipeline-quick.md" if args.quick else "pipeline.md")
    out.write_text(f"# Pipeline benchmark\n\n- date: {stamp}\n- machine: {os.cpu_count()} "
                   f"CPUs\n- runs per case: {runs}\n\n{table}\n")
    print(f"written to {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
