"""What operators and users look at: health, readiness, metrics, OpenAPI docs, the CLIs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import httpx
import pytest


def test_health_readiness_and_openapi(platform):
    assert httpx.get(f"{platform.url}/healthz").json() == {"status": "ok"}
    assert httpx.get(f"{platform.url}/readyz").json() == {"status": "ready"}
    schema = httpx.get(f"{platform.url}/openapi.json").json()
    assert "/v1/services/{ns}/{name}/{version}/{method}" in schema["paths"]
    assert httpx.get(f"{platform.url}/docs").status_code == 200


def test_metrics_count_calls_per_service_version_method(platform):
    service = platform.connect("brass://brass/pointcloud_filter")
    import brass

    cloud = brass.PointCloud(xyz=[[0, 0, 0], [1, 1, 1]])
    service.crop(cloud, [0, 0, 0], [0.5, 0.5, 0.5], False)
    assert httpx.get(f"{platform.url}/metrics").status_code == 401   # operators only
    with platform.http() as http:
        text = http.get("/metrics").text
    line = next(line for line in text.splitlines() if line.startswith("brass_calls_total{")
                and 'method="crop"' in line)
    assert 'service="brass/pointcloud_filter"' in line and 'version="1.0.0"' in line
    assert float(line.rsplit(" ", 1)[1]) >= 1
    assert "brass_call_duration_seconds_bucket" in text
    assert "brass_queue_in_flight" in text


@pytest.mark.parametrize("args", [["--help"], ["up", "--help"], ["call", "--help"],
                                  ["services", "--help"], ["dataset", "--help"]])
def test_cli_help(args):
    done = subprocess.run([sys.executable, "-m", "brass._cli", *args], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0 and "usage:" in done.stdout


def test_load_service_help():
    done = subprocess.run([sys.executable, "-c", "import sys; from brass._cli import "
                           "load_service_main as m; sys.argv[0]='brass_load_service'; "
                           "sys.exit(m())", "--help"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and "--module" in done.stdout


def _run(platform, *args):
    env = {**os.environ, "BRASS_HOME": str(platform.home), "BRASS_URL": platform.url}
    return subprocess.run([sys.executable, "-m", "brass._cli", *args], capture_output=True,
                          text=True, env=env, timeout=120)


def test_cli_services_and_call(platform):
    listing = _run(platform, "services")
    assert listing.returncode == 0 and "brass/pointcloud_filter" in listing.stdout
    shown = _run(platform, "services", "brass/pointcloud_filter")
    assert "crop(point_cloud: PointCloud" in shown.stdout
    called = _run(platform, "call", "brass/pointcloud_filter", "crop",
                  "-i", 'point_cloud={"xyz": [[0, 0, 0], [2, 2, 2]]}',
                  "-i", "box_min=[-1, -1, -1]", "-i", "box_max=[1, 1, 1]",
                  "-i", "organized=false")
    assert called.returncode == 0, called.stderr
    assert json.loads(called.stdout)["outputs"]["removed"] == 1


def test_cli_reports_server_errors(platform):
    failed = _run(platform, "call", "brass/pointcloud_filter", "crop", "-i", "point_cloud=1",
                  "-i", "box_min=[0,0,0]", "-i", "box_max=[1,1,1]", "-i", "organized=false")
    assert failed.returncode == 1
    assert "ValidationError" in failed.stderr and "point_cloud" in failed.stderr


def test_load_service_cli(platform):
    env = {**os.environ, "BRASS_HOME": str(platform.home), "BRASS_URL": platform.url,
           "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run([sys.executable, "-c", "import sys; from brass._cli import "
                           "load_service_main as m; sys.exit(m())", "test/cli_loaded",
                           "--module", "brass_test_services:Echo", "--version", "3.1.4",
                           "--replicas", "0"], capture_output=True, text=True, env=env,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert "test/cli_loaded@3.1.4 loaded" in done.stdout
    bad = subprocess.run([sys.executable, "-c", "import sys; from brass._cli import "
                          "load_service_main as m; sys.exit(m())", "test/x", "--module",
                          "no_such_module:Thing"], capture_output=True, text=True, env=env,
                         timeout=120)
    assert bad.returncode == 2 and "no_such_module" in bad.stderr


def test_metrics_show_queue_depth(platform):
    from brass_test_services import Slow

    platform.load(Slow, "test/queued")
    service = platform.connect("brass://test/queued")
    jobs = [service.sleep.submit(1.0, "") for _ in range(3)]

    def gauges():
        with platform.http() as http:
            text = http.get("/metrics").text
        lines = [line for line in text.splitlines() if 'service="test/queued"' in line]
        values = {line.split("{")[0]: float(line.rsplit(" ", 1)[1]) for line in lines}
        return values if values.get("brass_queue_depth", 0) >= 1 and values.get(
            "brass_queue_running") == 1 else None

    from conftest import wait_for

    seen = wait_for(gauges, 30, interval_s=0.1, what="a queue in the metrics")
    assert seen["brass_queue_depth"] >= 1
    for job in jobs:
        job.wait(timeout_s=60)


def test_several_gateway_processes_share_the_port(tmp_path):
    from brass_test_services import Echo

    from conftest import start_platform, stop_platform, wait_for

    running = start_platform(tmp_path, args=("--no-bundled", "--gateways", "2"))
    try:
        running.load(Echo, "test/shared_port")
        seen: set[str] = set()

        def both_answered() -> bool:
            with httpx.Client(base_url=running.url, headers={
                    "authorization": f"Bearer {running.token}"}) as fresh:  # a new connection
                response = fresh.post("/v1/services/test/shared_port/latest/echo",
                                      json={"inputs": {"value": 1}})
            assert response.status_code == 200, response.text
            seen.add(response.headers["x-brass-gateway"])
            return len(seen) == 2

        wait_for(both_answered, 60, interval_s=0.01, what="both gateway processes to answer")
    finally:
        stop_platform(running)
