"""Gateway processes of the embedded platform.

One gateway process tops out at one core. ``brass up --gateways N`` starts N − 1 more
processes that accept connections on the same listening socket (the kernel hands each new
connection to one of them); each has its own reply stream and dispatcher, and control-plane
requests that land on them write the desired state to Redis, where the main process's replica
controller picks it up.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
from typing import Any

from brass_datasets.leaderboard_api import leaderboard_router
from brass_gateway.app import create_app
from brass_gateway.front import create_asgi
from brass_gateway.settings import GatewaySettings

from .api import registry_router
from .autoscaler import autoscale_router
from .controller import ReplicaController
from .dataset_api import dataset_router
from .datasets import open_dataset_store
from .runtimes import die_with_parent
from .tokens_api import tokens_router


def platform_app(settings: GatewaySettings, controller: ReplicaController | None) -> Any:
    """The ASGI app of one gateway process: data plane plus the registry's API."""
    store = open_dataset_store(settings.home / "datasets")
    return create_asgi(create_app(settings, extra_routers=(registry_router(controller),
                                                           autoscale_router(controller),
                                                           dataset_router(store),
                                                           leaderboard_router(store),
                                                           tokens_router())))


def uvicorn_config(app: Any, **kwargs: Any) -> Any:
    import uvicorn

    from brass_gateway.http_protocol import GatewayHttpProtocol

    return uvicorn.Config(app, loop="uvloop", http=GatewayHttpProtocol, log_level="warning",
                          access_log=False, proxy_headers=False, timeout_graceful_shutdown=5,
                          **kwargs)


def spawn_gateways(count: int, sock: socket.socket,
                   settings: GatewaySettings) -> list[subprocess.Popen[bytes]]:
    """Start ``count`` extra gateway processes serving ``sock``."""
    sock.set_inheritable(True)
    env = {**os.environ, "BRASS_REDIS_URL": settings.redis_url,
           "BRASS_HOME": str(settings.home),
           "BRASS_ALLOW_ANONYMOUS": "1" if settings.allow_anonymous else "",
           "BRASS_MAX_BODY_BYTES": str(settings.max_body_bytes)}
    if settings.payload_dir is not None:
        env["BRASS_PAYLOAD_DIR"] = str(settings.payload_dir)
    if settings.materialize_cache is not None:
        env["BRASS_GATEWAY_MATERIALIZE"] = str(settings.materialize_cache)
    log = open(settings.home / "logs" / "gateways.log", "ab")  # noqa: SIM115
    return [subprocess.Popen([sys.executable, "-m", "brass_registry.gateways",
                              "--fd", str(sock.fileno())], env=env, pass_fds=(sock.fileno(),),
                             stdout=log, stderr=subprocess.STDOUT,
                             preexec_fn=die_with_parent)
            for _ in range(count)]


def stop_gateways(processes: list[subprocess.Popen[bytes]]) -> None:
    for process in processes:
        process.terminate()
    for process in processes:
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m brass_registry.gateways",
        description="A gateway process configured by the environment (BRASS_REDIS_URL, "
                    "BRASS_HOME, ...): one more of 'brass up', serving an inherited listening "
                    "socket (--fd), or a gateway of its own (--host/--port, as in "
                    "docker-compose.yml).")
    parser.add_argument("--fd", type=int, help="the inherited listening socket's fd")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (127.0.0.1)")
    parser.add_argument("--port", type=int, default=8470, help="port to listen on (8470)")
    args = parser.parse_args(argv)
    import uvicorn

    from brass_gateway.logs import configure

    configure()
    app = platform_app(GatewaySettings.from_env(), None)
    if args.fd is None:
        uvicorn.Server(uvicorn_config(app, host=args.host, port=args.port)).run()
        return 0
    # The socket object is made here, not by uvicorn's ``fd=``: that one assumes a Unix
    # socket, so TCP connections would lose TCP_NODELAY and wait on delayed ACKs (~40 ms).
    sock = socket.socket(fileno=args.fd)
    uvicorn.Server(uvicorn_config(app)).run(sockets=[sock])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
