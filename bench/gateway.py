"""Gateway benchmark: Brass against a plain FastAPI echo, measured in one run.

The script starts, on 127.0.0.1 only, a plain FastAPI echo (``bench_baseline.py`` under uvicorn
with uvloop and httptools, one worker, no access log) and an embedded Brass platform
(``brass up --no-bundled`` in a temporary ``BRASS_HOME``) with the ``Echo`` service of
``bench_services.py`` loaded at one replica. It then measures, for both:

* latency: sequential calls over one persistent ``httpx.Client`` after a warm-up, p50/p99, in
  five rounds that alternate the baseline and Brass (so that the machine's drift during the
  run weighs on both alike), for
  a small JSON value and for a 640×480 organized colored point cloud (xyz float32 + rgb
  uint8: 4.6 MB binary, 6.1 MB verbose; the issue's "≈4.9 MB"), each in the verbose (JSON,
  base64 arrays) and the binary (msgpack) encoding. The baseline parses and re-serializes
  JSON bodies and returns binary bodies as they came; the first reply of each case is
  checked to be the input;
* throughput: ``wrk`` with 2 threads and 16 connections POSTing the small JSON call; calls/s,
  and the count of non-2xx replies and socket errors (which must be zero).

It prints one markdown table (baseline, Brass, ratio, target, pass/fail) and writes it with
the date, machine and versions to ``bench/results/gateway.md`` (``gateway-quick.md`` with
``--quick``); a full run also refreshes the table in ``bench/README.md``. The exit status is
1 when a target is missed. Every process it starts is stopped at the end (``bench_procs``).
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import json
import os
import platform
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from bench_procs import brass_up, free_port, get_ok, spawn, wait_for
from bench_services import Echo
from tqdm import tqdm

import brass
from brass._codec import Encoding, decode, encode_binary, encode_verbose

HERE = Path(__file__).resolve().parent
SERVICE = "bench/echo@1.0.0"
CALLS = "/v1/services/bench/echo/1.0.0"
ROUNDS = 5  # latency is measured in rounds that alternate the baseline and Brass
SMALL = {"robot": "arm-1", "joints": [0.0, -1.57, 1.2, 0.0, 0.4, 3.14], "gripper": True}
WRK_LUA = """wrk.method = "POST"
wrk.body = [==[%(body)s]==]
%(headers)s
done = function(summary, latency, requests)
  local e = summary.errors
  io.write(string.format('WRK_JSON {"requests":%%.0f,"duration_us":%%.0f,"non2xx":%%.0f,'
    .. '"socket_errors":%%.0f,"p50_us":%%.0f,"p99_us":%%.0f}\\n', summary.requests,
    summary.duration, e.status, e.connect + e.read + e.write + e.timeout,
    latency:percentile(50), latency:percentile(99)))
end
"""


@dataclass
class Case:
    name: str          # "small verbose", ...
    method: str        # Echo's method
    media: str         # content type and accept
    body: bytes
    inputs: dict[str, Any]
    calls: int
    warmup: int


@contextmanager
def servers(tmp: Path, gateways: int = 1) -> Iterator[tuple[str, str, str]]:
    """Baseline URL, Brass URL and Brass token; everything stopped on exit."""
    with brass_up(tmp, "--no-bundled", "--gateways", str(gateways)) as up:
        port = free_port()
        up.leaders.append(spawn([sys.executable, "-m", "uvicorn", "bench_baseline:app",
                                 "--host", "127.0.0.1", "--port", str(port), "--loop",
                                 "uvloop", "--http", "httptools", "--workers", "1",
                                 "--no-access-log", "--log-level", "warning"], up.env,
                                tmp / "baseline.log"))
        baseline = f"http://127.0.0.1:{port}"
        wait_for(lambda: get_ok(f"{baseline}/openapi.json"), 60, "the baseline server")
        with brass.Client(up.url, token=up.token) as client:
            client.load(brass.build_manifest(Echo, "bench", "echo"), replicas=1)
        wait_for(lambda: (r := get_ok(f"{up.url}/v1/workers", headers=up.auth))
                 and r.json()["workers"].get(SERVICE), 60, f"a worker of {SERVICE}")
        yield baseline, up.url, up.token


def make_cases(quick: bool) -> list[Case]:
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(480, 640, 3)).astype(np.float32)
    xyz[::7, ::5] = np.nan
    rgb = rng.integers(0, 256, size=(480, 640, 3), dtype=np.uint8)
    cloud = brass.PointCloud(xyz=xyz, rgb=rgb, frame="camera",
                             intrinsics=brass.CameraIntrinsics(640, 480, 525, 525, 320, 240))
    small, large = {"value": SMALL}, {"point_cloud": cloud}
    large_wire = {"point_cloud": brass.PointCloud.to_wire(cloud)}
    n_small, n_large = (60, 10) if quick else (1000, 300)
    return [
        Case("small verbose", "echo", Encoding.VERBOSE.value,
             encode_verbose({"inputs": small}), small, n_small, 30),
        Case("small binary", "echo", Encoding.BINARY.value,
             encode_binary({"inputs": small}), small, n_small, 30),
        Case("640×480 cloud verbose", "echo_cloud", Encoding.VERBOSE.value,
             encode_verbose({"inputs": large_wire}), large, n_large, 3),
        Case("640×480 cloud binary", "echo_cloud", Encoding.BINARY.value,
             encode_binary({"inputs": large_wire}), large, n_large, 3),
    ]


def echoed(response: httpx.Response, case: Case, key: str) -> bool:
    """Did the reply carry the inputs back (``key``: "outputs" for Brass, "inputs" else)?"""
    tree = decode(response.content, Encoding.from_content_type(response.headers["content-type"]))
    got = tree[key]
    if "point_cloud" in case.inputs:
        return bool(brass.PointCloud.from_wire(got["point_cloud"], "reply")
                    == case.inputs["point_cloud"])
    return bool(got == case.inputs)


def latencies(url: str, case: Case, headers: dict[str, str], key: str, label: str,
              calls: int | None = None, warmup: int | None = None) -> list[float]:
    """Milliseconds of each of ``calls`` (default ``case.calls``) sequential calls, after
    ``warmup`` (default ``case.warmup``)."""
    headers = {**headers, "content-type": case.media, "accept": case.media}
    calls = case.calls if calls is None else calls
    warmup = case.warmup if warmup is None else warmup
    times = []
    with httpx.Client(timeout=120, headers=headers) as client:
        for i in tqdm(range(warmup + calls), desc=f"{label:8s} {case.name}",
                      unit="call", file=sys.stderr, leave=False):
            started = time.perf_counter()
            response = client.post(url, content=case.body)
            elapsed = (time.perf_counter() - started) * 1000
            if response.status_code != 200:
                raise RuntimeError(f"{label} {case.name}: {response.status_code} "
                                   f"{response.text[:300]}")
            if i == 0 and not echoed(response, case, key):
                raise RuntimeError(f"{label} {case.name}: the reply is not the input")
            if i >= warmup:
                times.append(elapsed)
    return times


def alternated(targets: dict[str, tuple[str, dict[str, str], str]],
               case: Case) -> dict[str, list[float]]:
    """``latencies`` of each target (label -> url, headers, key) in ROUNDS rounds that
    alternate the targets and their order, so that drift in the machine's speed during a
    run (other work, the host) weighs on each alike: the first round warms up fully, the
    later ones with a few calls on their new connection."""
    times: dict[str, list[float]] = {label: [] for label in targets}
    labels = list(targets)
    for round_ in range(ROUNDS):
        for label in labels if round_ % 2 == 0 else labels[::-1]:
            url, headers, key = targets[label]
            times[label] += latencies(url, case, headers, key, label, case.calls // ROUNDS,
                                      case.warmup if round_ == 0 else max(1, case.warmup // 10))
    return times


def wrk(url: str, body: bytes, headers: dict[str, str], seconds: int, tmp: Path,
        label: str) -> dict[str, float]:
    lines = "\n".join(f'wrk.headers["{k}"] = "{v}"' for k, v in headers.items())
    script = tmp / f"wrk-{label}.lua"
    script.write_text(WRK_LUA % {"body": body.decode(), "headers": lines})
    print(f"wrk: {label}, 2 threads, 16 connections, {seconds} s ...", file=sys.stderr)
    out = subprocess.run(["wrk", "-t2", "-c16", f"-d{seconds}s", "--timeout", "10s",
                          "-s", str(script), url], capture_output=True, text=True, check=True)
    line = next(x for x in out.stdout.splitlines() if x.startswith("WRK_JSON "))
    result: dict[str, float] = json.loads(line.removeprefix("WRK_JSON "))
    result["rps"] = result["requests"] / (result["duration_us"] / 1e6)
    return result


def pct(times: list[float], q: int) -> float:
    return float(np.percentile(times, q))


def row(name: str, base: float, ours: float, target: str, ok: bool | None,
        unit: str = "ms") -> str:
    ratio = ours / base if base else float("inf")
    verdict = "" if ok is None else ("pass" if ok else "**FAIL**")
    return (f"| {name} | {base:,.2f} {unit} | {ours:,.2f} {unit} | {ratio:.2f}× | {target} "
            f"| {verdict} |")


def table(lat: dict[tuple[str, str], list[float]], rates: dict[str, dict[str, float]],
          cases: list[Case]) -> str:
    lines = ["| case | FastAPI echo | Brass | ratio | target | result |",
             "| --- | ---: | ---: | ---: | --- | --- |"]
    targets = {"small verbose": 2.5, "small binary": 2.5, "640×480 cloud binary": 1.5}
    for case in cases:
        base, ours = lat["baseline", case.name], lat["brass", case.name]
        limit = targets.get(case.name)
        lines.append(row(f"{case.name} p50", pct(base, 50), pct(ours, 50),
                         f"≤ {limit}×" if limit else "", None if limit is None else
                         pct(ours, 50) <= limit * pct(base, 50)))
        lines.append(row(f"{case.name} p99", pct(base, 99), pct(ours, 99), "", None))
    b, o = rates["baseline"], rates["brass"]
    lines.append(row("calls/s, 16 connections (wrk, small verbose)", b["rps"], o["rps"],
                     "≥ 0.4×", o["rps"] >= 0.4 * b["rps"], unit="/s"))
    lines.append(f"| wrk: non-2xx/3xx replies / socket errors | {b['non2xx']:.0f} / "
                 f"{b['socket_errors']:.0f} | {o['non2xx']:.0f} / {o['socket_errors']:.0f} "
                 f"| | 0 | {'pass' if o['non2xx'] + o['socket_errors'] == 0 else '**FAIL**'} |")
    for size in ("small", "640×480 cloud"):
        vb = [pct(lat[who, f"{size} verbose"], 50) / pct(lat[who, f"{size} binary"], 50)
              for who in ("baseline", "brass")]
        lines.append(f"| {size} p50, verbose ÷ binary | {vb[0]:.2f}× | {vb[1]:.2f}× | | "
                     f"Brass ≤ 10× | {'pass' if vb[1] <= 10 else '**FAIL**'} |")
    return "\n".join(lines)


def git(*args: str) -> str:
    out = subprocess.run(["git", *args], cwd=HERE.parent, capture_output=True, text=True)
    return out.stdout.strip()


def environment(cases: list[Case], seconds: int, load: str) -> str:
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text()
                .splitlines() if line.startswith("model name")), platform.processor())
    names = ["brass", "brass-gateway", "fastapi", "starlette", "uvicorn", "uvloop",
             "httptools", "httpx", "msgpack", "numpy", "redis"]
    versions = ", ".join(f"{n} {importlib.metadata.version(n)}" for n in names)
    wrk_version = subprocess.run(["wrk", "-v"], capture_output=True, text=True).stdout.split()
    sizes = ", ".join(f"{c.name} {len(c.body):,} B" for c in cases)
    return (f"- date: {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}\n"
            f"- machine: {os.cpu_count()} CPUs (nproc {len(os.sched_getaffinity(0))}), {cpu}, "
            f"{platform.platform()}\n"
            f"- versions: Python {platform.python_version()}, {versions}, "
            f"wrk {wrk_version[1] if len(wrk_version) > 1 else '?'}\n"
            f"- load average (1/5/15 min) before the run: {load} (other work on the machine "
            "skews the numbers)\n"
            f"- code: commit {git('rev-parse', '--short', 'HEAD') or '?'}, "
            f"{len(git('status', '--porcelain', '--', '.', ':!bench').splitlines())} files "
            "changed outside bench/ and not committed\n"
            f"- request bodies: {sizes}\n"
            f"- calls per case: {cases[0].calls} small, {cases[2].calls} cloud (after "
            f"{cases[0].warmup}/{cases[2].warmup} warm-up), in {ROUNDS} rounds alternating the "
            f"baseline and Brass; wrk -t2 -c16 -d{seconds}s")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: fewer calls and a 3 s wrk (writes gateway-quick.md)")
    parser.add_argument("--gateways", type=int, default=1,
                        help="gateway processes of 'brass up' (the baseline has one)")
    args = parser.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the clean-up on SIGTERM too
    if shutil.which("wrk") is None:
        raise SystemExit("wrk is missing: apt-get install -y wrk")
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    cases, seconds = make_cases(args.quick), 3 if args.quick else 10
    lat: dict[tuple[str, str], list[float]] = {}
    rates: dict[str, dict[str, float]] = {}
    with ExitStack() as stack:
        tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="brass-bench-")))
        baseline, url, token = stack.enter_context(servers(tmp, args.gateways))
        auth = {"authorization": f"Bearer {token}"}
        for case in cases:
            path = "/json" if case.media == Encoding.VERBOSE.value else "/raw"
            measured = alternated({"baseline": (baseline + path, {}, "inputs"),
                                   "brass": (f"{url}{CALLS}/{case.method}", auth, "outputs")},
                                  case)
            lat["baseline", case.name], lat["brass", case.name] = (measured["baseline"],
                                                                   measured["brass"])
        json_headers = {"Content-Type": Encoding.VERBOSE.value}
        rates["baseline"] = wrk(f"{baseline}/json", cases[0].body, json_headers, seconds,
                                tmp, "baseline")
        rates["brass"] = wrk(f"{url}{CALLS}/echo", cases[0].body,
                             {**json_headers, "Authorization": f"Bearer {token}"}, seconds,
                             tmp, "brass")
    result = table(lat, rates, cases)
    print(result)
    report = (f"# Gateway benchmark\n\n{environment(cases, seconds, load)}\n"
              f"- Brass gateway processes: {args.gateways}\n\n{result}\n")
    name = "gateway-quick.md" if args.quick else (
        "gateway.md" if args.gateways == 1 else f"gateway-{args.gateways}gw.md")
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / name).write_text(report)
    readme = HERE / "README.md"
    if not args.quick and args.gateways == 1 and readme.exists():
        block = re.compile(r"(<!-- gateway-table -->\n).*?(<!-- /gateway-table -->)", re.S)
        body = report.removeprefix("# Gateway benchmark\n\n")
        readme.write_text(block.sub(lambda m: f"{m[1]}{body}\n{m[2]}", readme.read_text()))
    print(f"written to {HERE / 'results' / name}", file=sys.stderr)
    return 0 if "FAIL" not in result else 1


if __name__ == "__main__":
    sys.exit(main())
