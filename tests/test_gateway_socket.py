"""The gateway's unix socket beside Redis's: Docker replicas, which have no network, call
other services through it (``self.call``), with the same checks as over TCP."""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx

import brass
from brass._peer import GatewayPeerCaller
from brass_registry.docker_runtime import GATEWAY_SOCKET


def _socket(platform: Any) -> Path:
    redis_socket = urlsplit((platform.home / "redis_url").read_text().strip()).path
    return Path(redis_socket).parent / GATEWAY_SOCKET


def test_the_gateway_answers_on_its_unix_socket(platform: Any) -> None:
    path = _socket(platform)
    assert path.is_socket()
    transport = httpx.HTTPTransport(uds=str(path))
    with httpx.Client(transport=transport, base_url="http://brass-gateway") as http:
        assert http.get("/healthz").status_code == 200
        assert http.get("/v1/services").status_code == 401     # a token is still needed
    with brass.Client("http://brass-gateway", token=platform.token,
                      transport=httpx.HTTPTransport(uds=str(path))) as client:
        names = [s["service"] if isinstance(s, dict) else s for s in client.services()]
        assert any("brass/pointcloud_filter" in str(n) for n in names)


def test_a_peer_caller_takes_a_unix_gateway_url() -> None:
    caller = GatewayPeerCaller("unix:///run/brass-redis/gateway.sock")
    assert caller.gateway_url == "http://brass-gateway"
    assert GatewayPeerCaller("http://127.0.0.1:8470").gateway_url == "http://127.0.0.1:8470"
