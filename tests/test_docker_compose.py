"""docker-compose.yml against the code: one worker service per bundled service, serving
the version and class the registry loads, each with a health check and a restart policy;
and, where docker-compose is installed, the file validates."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import httpx
import pytest
import yaml

from brass_gateway.http_protocol import GatewayHttpProtocol
from brass_registry.bundled import bundled_manifests
from brass_registry.gateways import uvicorn_config
from conftest import ROOT, free_port, stop_process, wait_for

COMPOSE = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]


def _argument(command: list[str], flag: str) -> str:
    return command[command.index(flag) + 1]


def test_every_bundled_service_has_a_matching_worker_service():
    for manifest in bundled_manifests():
        worker = SERVICES.get(manifest.name)
        assert worker is not None, f"docker-compose.yml has no worker for {manifest.name}"
        command = worker["command"]
        assert _argument(command, "--service") == f"{manifest.qualified_name}@{manifest.version}"
        assert _argument(command, "--entry") == manifest.runtime.entry
        assert worker["environment"]["BRASS_SERVICE"] == _argument(command, "--service")


def test_services_have_health_checks_restart_policies_and_limits():
    for name, service in SERVICES.items():
        assert service.get("healthcheck"), f"{name} has no health check"
        assert service.get("restart") == "unless-stopped", f"{name} has no restart policy"
        assert not service.get("privileged")
    for manifest in bundled_manifests():
        worker = SERVICES[manifest.name]
        assert worker["cpus"] == 1 and worker["read_only"] is True
        assert worker["cap_drop"] == ["ALL"]
        assert "home:/brass/home" not in worker["volumes"]  # no token for service code


@pytest.mark.skipif(shutil.which("docker-compose") is None,
                    reason="docker-compose is not installed (apt-get install docker-compose)")
def test_docker_compose_accepts_the_file():
    done = subprocess.run(["docker-compose", "-f", str(ROOT / "docker-compose.yml"), "config",
                           "-q"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr


def test_redis_keeps_an_append_only_file_on_a_volume():
    dockerfile = (ROOT / "docker" / SERVICES["redis"]["build"]["dockerfile"]).read_text()
    assert '"--appendonly", "yes"' in dockerfile and '"--dir", "/data"' in dockerfile
    assert "redis-data:/data" in SERVICES["redis"]["volumes"]


def _healthy(url: str) -> bool:
    try:
        return httpx.get(f"{url}/healthz", timeout=2).status_code == 200
    except httpx.TransportError:
        return False


def test_the_gateway_command_serves_with_the_gateways_http_protocol(redis_server, tmp_path):
    command = SERVICES["gateway"]["command"]
    assert command[:3] == ["python", "-m", "brass_registry.gateways"]
    assert uvicorn_config(None).http is GatewayHttpProtocol  # body sinks for large calls
    port = free_port()
    argv = [sys.executable, *command[1:]]
    argv[argv.index("--host") + 1], argv[argv.index("--port") + 1] = "127.0.0.1", str(port)
    env = {**os.environ, "BRASS_REDIS_URL": f"unix://{redis_server.socket_file}",
           "BRASS_HOME": str(tmp_path)}
    process = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    try:
        wait_for(lambda: process.poll() is not None or _healthy(f"http://127.0.0.1:{port}"),
                 60, what="the gateway of docker-compose.yml's command")
        assert process.poll() is None, process.stderr.read().decode()[-2000:]
    finally:
        stop_process(process, 15)
