"""Docker end to end: services built with ``brass_build_docker``, loaded with
``brass_load_service`` and served by containers of a real ``brass up``, through the gateway.

Needs a Docker engine and the base images (``make base-image``; the session fixture builds
what is missing or changed). Without an engine the tests skip, saying why, except under CI
(``CI`` set), where they fail: CI must run them.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import brass
from conftest import ROOT, Platform, start_platform, stop_platform, wait_for

pytestmark = [pytest.mark.docker, pytest.mark.slow]
BIN = Path(sys.executable).parent
FILTER_DOCKERFILE = ROOT / "services/pointcloud_filter/pointcloud_filter.docker"
HULL_DOCKERFILE = ROOT / "examples/compiled_service/compiled_service.docker"


def engine_or_skip() -> Any:
    from brass._docker_cli import DockerUnavailable, docker_client

    try:
        return docker_client()
    except DockerUnavailable as exc:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the Docker tests, but: {exc.message}")
        pytest.skip(f"no Docker engine: {exc.message}")


def run_cli(*command: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    done = subprocess.run([str(BIN / command[0]), *command[1:]], cwd=cwd, text=True,
                          capture_output=True, timeout=900)
    assert done.returncode == 0, f"{command} failed:\n{done.stdout}\n{done.stderr}"
    return done


@pytest.fixture(scope="session")
def engine() -> Any:
    client = engine_or_skip()
    done = subprocess.run([sys.executable, str(ROOT / "docker/build_base.py")], text=True,
                          capture_output=True, timeout=1800)
    assert done.returncode == 0, f"make base-image failed:\n{done.stdout}\n{done.stderr}"
    return client


@pytest.fixture(scope="session")
def images(engine: Any) -> dict[str, str]:
    """Service images: the bundled filter under two names, and the compiled example."""
    built = {}
    for ref, dockerfile in (("test/pointcloud_filter", FILTER_DOCKERFILE),
                            ("test/filter_autoscaled", FILTER_DOCKERFILE),
                            ("example/convex_hull", HULL_DOCKERFILE)):
        out = run_cli("brass_build_docker", ref, str(dockerfile)).stdout
        built[ref] = out.split()[1]  # "built TAG (...)"
    return built


def platform_containers(engine: Any, platform: Platform, service: str | None = None) -> list[Any]:
    from brass_registry.docker_runtime import DockerRuntimeConfig

    platform_id = DockerRuntimeConfig(platform.home, "", None).platform_id
    labels = [f"brass.platform={platform_id}"]
    if service:
        labels.append(f"brass.service={service}")
    from docker.errors import NotFound

    # Listed sparse and inspected one by one: a list that inspects them itself fails with
    # NotFound when the autoscaler removes one between the two steps.
    found = []
    for container in engine.containers.list(all=True, sparse=True, filters={"label": labels}):
        try:
            container.reload()
        except NotFound:
            continue  # removed since it was listed: no longer the platform's
        found.append(container)
    return found


@pytest.fixture(scope="module")
def docker_platform(engine: Any, images: dict[str, str],
                    tmp_path_factory: pytest.TempPathFactory) -> Iterator[Platform]:
    home = tmp_path_factory.mktemp("brass-docker-home")
    running = start_platform(home, {"BRASS_DOCKER_CPUS": "1", "BRASS_DOCKER_MEMORY": "1g"},
                             args=("--no-bundled",))
    try:
        yield running
    finally:
        stop_platform(running)
        leftovers = platform_containers(engine, running)
        for container in leftovers:  # a failed stop must not leave containers behind
            container.remove(force=True)
        assert not leftovers, f"brass up left containers: {[c.name for c in leftovers]}"


def load(platform: Platform, ref: str, *extra: str) -> None:
    env = {**os.environ, "BRASS_URL": platform.url, "BRASS_TOKEN": platform.token}
    done = subprocess.run([str(BIN / "brass_load_service"), ref, *extra], env=env, text=True,
                          capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr


def set_replicas(platform: Platform, service: str, count: int) -> None:
    ns_name, _, version = service.partition("@")
    with platform.http() as http:
        response = http.put(f"/v1/services/{ns_name}/{version}/replicas",
                            json={"replicas": count})
    assert response.status_code == 200, response.text


def cloud(points: int, seed: int = 0) -> brass.PointCloud:
    xyz = np.random.default_rng(seed).uniform(-1, 1, (points, 3)).astype(np.float32)
    return brass.PointCloud(xyz=xyz)


def test_image_labels_hold_the_manifest_and_no_source(engine, images):
    from brass._docker_cli import manifest_of_image

    manifest = manifest_of_image(engine, images["test/pointcloud_filter"])
    assert manifest.qualified_name == "test/pointcloud_filter"
    assert [m.name for m in manifest.methods] == ["crop", "remove_robot", "voxel_downsample",
                                                  "remove_outliers"]
    assert manifest.runtime.image == images["test/pointcloud_filter"]
    listing = engine.containers.run(images["test/pointcloud_filter"],
                                    ["find", "/opt/service", "-name", "*.py*"], remove=True,
                                    network_mode="none").decode().split()
    assert any(name.endswith("service.pyc") for name in listing), listing
    assert not [name for name in listing if name.endswith(".py")], listing


def test_load_and_call_through_the_gateway(docker_platform, engine):
    load(docker_platform, "test/pointcloud_filter")
    service = "test/pointcloud_filter@1.0.0"
    wait_for(lambda: docker_platform.live_workers(service), 60, what="a container worker")
    filt = docker_platform.connect("brass://test/pointcloud_filter")
    given = cloud(20_000)
    kept, removed = filt.crop(given, [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], False)
    inside = np.all(np.abs(given.xyz) <= 0.5, axis=1)
    assert removed == int(np.count_nonzero(~inside))
    np.testing.assert_array_equal(kept.xyz, given.xyz[inside])
    assert len(platform_containers(engine, docker_platform, service)) == 1


def test_replica_containers_are_confined(docker_platform, engine):
    service = "test/pointcloud_filter@1.0.0"
    wait_for(lambda: docker_platform.live_workers(service), 60, what="a container worker")
    container = platform_containers(engine, docker_platform, service)[0]
    host = container.attrs["HostConfig"]
    assert host["NanoCpus"] == 1_000_000_000 and host["Memory"] == 1024 ** 3
    assert host["ReadonlyRootfs"] is True and host["Privileged"] is False
    assert host["CapDrop"] == ["ALL"] and "no-new-privileges" in host["SecurityOpt"]
    assert host["NetworkMode"] == "none"
    uid, _, gid = container.attrs["Config"]["User"].partition(":")
    if os.geteuid() == 0:  # service code never runs as root: the version's own account
        from brass_registry.worker_user import UID_BASE

        assert int(uid) >= UID_BASE and int(uid) != 0
    else:
        assert (int(uid), int(gid)) == (os.getuid(), os.getgid())
    env = dict(e.split("=", 1) for e in container.attrs["Config"]["Env"])
    assert env["OMP_NUM_THREADS"] == "1"
    assert env["BRASS_GATEWAY_URL"] == "unix:///run/brass-redis/gateway.sock"
    assert not any("redis" in arg for arg in container.attrs["Args"])  # no password in argv


def test_replicas_log_in_as_their_own_redis_user(docker_platform, engine):
    """The container's broker URL names the version's ACL user, which reaches its own
    stream but not another service's, nor the token digests."""
    from urllib.parse import unquote, urlsplit

    import redis as redis_lib

    service = "test/pointcloud_filter@1.0.0"
    wait_for(lambda: docker_platform.live_workers(service), 60, what="a container worker")
    container = platform_containers(engine, docker_platform, service)[0]
    env = dict(e.split("=", 1) for e in container.attrs["Config"]["Env"])
    url = urlsplit(env["BRASS_WORKER_REDIS_URL"])
    username, password = unquote(url.username or ""), unquote(url.password or "")
    assert username == f"worker:{service}"
    platform_socket = urlsplit((docker_platform.home / "redis_url").read_text().strip()).path
    worker = redis_lib.Redis(unix_socket_path=platform_socket, username=username,
                             password=password)
    from brass import _keys

    assert worker.exists(_keys.stream(service)) == 1         # its own stream
    with pytest.raises(redis_lib.exceptions.NoPermissionError):
        worker.exists(_keys.stream("test/other@1.0.0"))   # not another service's
    with pytest.raises(redis_lib.exceptions.NoPermissionError):
        worker.keys("*")


def test_three_replicas_all_serve_calls(docker_platform, engine):
    service = "test/pointcloud_filter@1.0.0"
    set_replicas(docker_platform, service, 3)
    wait_for(lambda: len(docker_platform.live_workers(service)) == 3, 90,
             what="three live container workers")
    assert len(platform_containers(engine, docker_platform, service)) == 3
    seen: set[str] = set()
    given = cloud(30_000)

    def one_call() -> None:
        filt = docker_platform.connect("brass://test/pointcloud_filter")
        seen.add(filt.remove_outliers.call(given, 16, 2.0, False).meta["worker"])

    for _ in range(20):  # bounded: three calls at a time until every replica answered
        threads = [threading.Thread(target=one_call) for _ in range(3)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=60)
        if len(seen) == 3:
            break
    assert seen == set(docker_platform.live_workers(service))


def test_sigkilled_container_loses_no_call(docker_platform, engine):
    service = "test/pointcloud_filter@1.0.0"
    set_replicas(docker_platform, service, 3)
    wait_for(lambda: len(docker_platform.live_workers(service)) == 3, 90,
             what="three live container workers")
    given = cloud(60_000, seed=1)
    results: list[int] = []
    failures: list[BaseException] = []

    def calls(count: int) -> None:
        filt = docker_platform.connect("brass://test/pointcloud_filter")
        for _ in range(count):
            try:
                results.append(filt.remove_outliers(given, 16, 2.0, False)[1])
            except BaseException as exc:
                failures.append(exc)

    threads = [threading.Thread(target=calls, args=(4,)) for _ in range(3)]
    for thread in threads:
        thread.start()
    redis = docker_platform.redis()
    from brass import _keys

    def busy_replica() -> str | None:
        consumers = redis.xinfo_consumers(_keys.stream(service), _keys.GROUP)
        busy = [c["name"].decode() for c in consumers if c["pending"] > 0]
        return busy[0] if busy else None

    victim_id = wait_for(busy_replica, 60, what="a replica with a call in flight")
    victim = next(c for c in platform_containers(engine, docker_platform, service)
                  if c.labels["brass.replica"] == victim_id)
    victim.kill(signal="SIGKILL")
    for thread in threads:
        thread.join(timeout=120)
    assert not failures, failures
    assert len(results) == 12 and len(set(results)) == 1  # the same answer every time
    wait_for(lambda: len(docker_platform.live_workers(service)) == 3
             and victim_id not in docker_platform.live_workers(service), 90,
             what="the killed container to be replaced")
    names = {c.labels["brass.replica"] for c in platform_containers(engine, docker_platform,
                                                                    service)}
    assert victim_id not in names and len(names) == 3
    assert (docker_platform.home / "logs" / f"test.{victim_id}.log").exists()


def test_brass_logs_shows_container_logs(docker_platform):
    env = {**os.environ, "BRASS_HOME": str(docker_platform.home)}
    done = subprocess.run([str(BIN / "brass"), "logs", "test/pointcloud_filter", "--tail",
                           "20"], env=env, text=True, capture_output=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "serving test/pointcloud_filter@1.0.0" in done.stdout


def test_nothing_in_the_api_reveals_the_image(docker_platform, images):
    tag = images["test/pointcloud_filter"]
    with docker_platform.http() as http:
        bodies = [http.get(path).text for path in (
            "/v1/services", "/v1/services/test/pointcloud_filter",
            "/v1/services/test/pointcloud_filter/1.0.0", "/v1/workers", "/v1/replicas",
            "/v1/autoscale", "/openapi.json")]
    for body in bodies:
        assert tag not in body and "brass_pointcloud_filter" not in body
        assert "/opt/service" not in body


def test_compiled_program_is_the_algorithm(docker_platform, engine, images, tmp_path):
    load(docker_platform, "example/convex_hull", "--version", "1.0.0")  # 1.0.1 may exist
    wait_for(lambda: docker_platform.live_workers("example/convex_hull@1.0.0"), 60,
             what="the compiled example's worker")
    hull = docker_platform.connect("brass://example/convex_hull@1.0.0")
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [1, 0], [0.5, 1.5]], float)
    vertices, area = hull.hull(square)
    np.testing.assert_array_equal(vertices, [[0, 0], [2, 0], [2, 2], [0, 2]])
    assert area == 4.0
    # The same image without the binary: the wrapper alone cannot answer.
    (tmp_path / "no_binary.docker").write_text(
        f"FROM {images['example/convex_hull']}\nUSER root\n"
        "RUN rm /opt/service/bin/convex_hull\nUSER 10001:10001\n")
    run_cli("brass_build_docker", "example/convex_hull", str(tmp_path / "no_binary.docker"),
            "--version", "1.0.1")
    load(docker_platform, "example/convex_hull", "--version", "1.0.1")
    wait_for(lambda: docker_platform.live_workers("example/convex_hull@1.0.1"), 60,
             what="the worker of the image without the binary")
    broken = docker_platform.connect("brass://example/convex_hull@1.0.1")
    with pytest.raises(brass.InternalError, match="error id"):
        broken.hull(square)


def test_autoscaling_containers_from_zero_to_max_and_back(docker_platform, engine):
    service = "test/filter_autoscaled@1.0.0"
    load(docker_platform, "test/filter_autoscaled", "--replicas", "0")
    with docker_platform.http() as http:
        response = http.put("/v1/services/test/filter_autoscaled/1.0.0/autoscale", json={
            "min_replicas": 0, "max_replicas": 3, "target_queue": 1, "target_wait_s": 0.5,
            "idle_s": 2})
    assert response.status_code == 200, response.text
    assert not platform_containers(engine, docker_platform, service)
    filt = docker_platform.connect("brass://test/filter_autoscaled")
    small = cloud(1_000)
    # The first call finds no replica: one starts for it, and the call waits.
    assert filt.crop(small, [-2, -2, -2], [2, 2, 2], False)[1] == 0

    def cold_start() -> float | None:
        with docker_platform.http() as http:
            return http.get("/v1/autoscale").json()["cold_start_s"].get(service)

    assert 0 < wait_for(cold_start, 10, what="the cold start to be recorded") < 60
    # A queue deeper than one call per replica: three replicas, then back to zero.
    given = cloud(60_000)
    peak: list[int] = []
    failures: list[BaseException] = []

    def calls() -> None:
        client = docker_platform.connect("brass://test/filter_autoscaled")
        for _ in range(3):
            try:
                client.remove_outliers(given, 16, 2.0, False)
            except BaseException as exc:
                failures.append(exc)

    threads = [threading.Thread(target=calls) for _ in range(4)]
    for thread in threads:
        thread.start()
    wait_for(lambda: peak.append(len(docker_platform.live_workers(service))) or
             peak[-1] == 3, 120, interval_s=0.2, what="three replicas under load")
    for thread in threads:
        thread.join(timeout=180)
    assert not failures, failures
    wait_for(lambda: not platform_containers(engine, docker_platform, service), 60,
             interval_s=0.2, what="the idle service to scale back to zero")
