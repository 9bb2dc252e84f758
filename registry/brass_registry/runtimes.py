"""Runtimes start and stop replicas of a service version. ``ProcessRuntime`` runs each
replica as a local ``python -m brass.worker`` subprocess; the Docker runtime (its own
module) implements the same ``Runtime`` protocol with containers."""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol
from urllib.parse import urlsplit

from brass._manifest import RuntimeKind, ServiceManifest

from .acl import RedisAcl
from .blobs import BLOB_STORE_ENV
from .processes import die_with_parent
from .worker_user import (
    FolderHandles,
    WorkerAccount,
    WorkerAccounts,
    interpreter,
    reachable_path,
    share_drop_box,
    share_socket,
    share_tree,
)


class ReplicaHandle(Protocol):
    """What a runtime other than local processes keeps of a replica (a container)."""

    def alive(self) -> bool: ...

    def terminate(self) -> None: ...


@dataclass
class Replica:
    service: str          # ns/name@1.2.3
    replica_id: str
    process: subprocess.Popen[bytes] | None = None
    log_path: Path | None = None
    handle: ReplicaHandle | None = None

    def alive(self) -> bool:
        if self.handle is not None:
            return self.handle.alive()
        return self.process is not None and self.process.poll() is None

    def terminate(self) -> None:
        """Ask the replica to stop, without waiting (``Runtime.stop`` waits)."""
        if self.handle is not None:
            self.handle.terminate()
        elif self.process is not None and self.process.poll() is None:
            self.process.terminate()


class Runtime(Protocol):
    kind: RuntimeKind

    def start(self, manifest: ServiceManifest) -> Replica: ...

    def stop(self, replica: Replica, timeout_s: float = 10.0) -> None: ...


def remote_blob_store() -> bool:
    """Whether the object store is across the network (S3), which workers must reach."""
    return os.environ.get(BLOB_STORE_ENV, "").strip().startswith("s3://")


class ProcessRuntime:
    """Replicas as local ``python -m brass.worker`` processes. With ``acl``, each service
    version's workers use their own Redis user (``acl.py``); with ``accounts`` (a platform
    running as root), their own uid (``worker_user.py``); with ``gateway_url``, their
    calls to other services go through the gateway."""

    kind = RuntimeKind.PROCESS

    def __init__(self, home: Path, redis_url: str, payload_dir: Path | None,
                 visibility_timeout_s: float = 10.0, extra_env: dict[str, str] | None = None,
                 acl: RedisAcl | None = None, accounts: WorkerAccounts | None = None,
                 gateway_url: str | None = None):
        self.home = home
        self.redis_url = redis_url
        self.payload_dir = payload_dir
        self.visibility_timeout_s = visibility_timeout_s
        self.extra_env = extra_env or {}
        self.acl = acl
        self.accounts = accounts
        self.gateway_url = gateway_url
        self.gateway_socket: Path | None = None   # the gateway's unix socket, when it has one
        (home / "logs").mkdir(parents=True, exist_ok=True)
        if accounts is not None:
            self._share_with(accounts.gid)

    def _share_with(self, gid: int) -> None:
        share_tree(self.home / "datasets", gid)
        share_tree(self.home / "cache" / "datasets", gid)
        if self.payload_dir is not None:
            share_drop_box(self.payload_dir, gid)
        socket = _socket_path(self.redis_url)
        if socket is not None:
            share_socket(socket, gid)

    def start(self, manifest: ServiceManifest) -> Replica:
        service = f"{manifest.qualified_name}@{manifest.version}"
        replica_id = f"{manifest.name}-{secrets.token_hex(3)}"
        log_path = self.home / "logs" / f"{manifest.namespace}.{replica_id}.log"
        handles = FolderHandles()
        try:
            command, env, account = self._command(manifest, service, replica_id, handles)
            with open(log_path, "ab") as log_file:
                process = subprocess.Popen(
                    command, stdout=log_file, stderr=subprocess.STDOUT, env=env,
                    start_new_session=True, pass_fds=tuple(handles.fds),
                    cwd=None if account is None else "/",
                    preexec_fn=die_with_parent if account is None else account.become)
        finally:
            handles.close()
        return Replica(service, replica_id, process, log_path)

    def _command(self, manifest: ServiceManifest, service: str, replica_id: str,
                 handles: FolderHandles) -> tuple[list[str], dict[str, str],
                                                  WorkerAccount | None]:
        account = self.accounts.for_service(service) if self.accounts else None
        # Without a network of its own (as root only: a namespace needs it), a worker reaches
        # the broker and the gateway through their unix sockets, the store through files.
        isolated = (account is not None and not manifest.runtime.network
                    and self.gateway_socket is not None and not remote_blob_store())
        if account is not None:
            account = replace(account, network=not isolated)
        redis_url = self.acl.worker_url(self.redis_url, service) if self.acl else self.redis_url
        python, python_env = ([sys.executable, "-m", "brass.worker"], {}) if account is None \
            else interpreter(account, handles)
        command = [*python, "--service", service,
                   "--entry", str(manifest.runtime.entry), "--home", str(self.home),
                   "--worker-id", replica_id,
                   "--visibility-timeout", str(self.visibility_timeout_s)]
        if self.payload_dir is not None:
            command += ["--payload-dir", str(self.payload_dir)]
        env = {**os.environ, **self.extra_env, **python_env, "PYTHONUNBUFFERED": "1"}
        paths = [p for p in (manifest.runtime.path, env.get("PYTHONPATH")) if p]
        if account is not None:
            # Folders the worker's uid could not reach by name: handed over open.
            command += ["--datasets-dir", handles.path(self.home / "datasets"),
                        "--cache-dir", handles.path(self.home / "cache" / "datasets")]
            socket = _socket_path(redis_url)
            if socket is not None:
                redis_url = redis_url.replace(str(socket), f"{handles.path(socket.parent)}/"
                                                           f"{socket.name}")
            paths = [reachable_path(p, account, handles)
                     for entry in paths for p in entry.split(os.pathsep) if p]
            env["HOME"] = "/tmp"
        if paths:
            env["PYTHONPATH"] = os.pathsep.join(paths)
        env["BRASS_WORKER_REDIS_URL"] = redis_url  # not in argv, which everyone can read
        if isolated:
            assert self.gateway_socket is not None
            env["BRASS_GATEWAY_URL"] = (f"unix://{handles.path(self.gateway_socket.parent)}/"
                                        f"{self.gateway_socket.name}")
        elif self.gateway_url:
            env["BRASS_GATEWAY_URL"] = self.gateway_url
        return command, env, account
    def stop(self, replica: Replica, timeout_s: float = 10.0) -> None:
        process = replica.process
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def _socket_path(redis_url: str) -> Path | None:
    """The unix socket of a ``unix://`` Redis URL."""
    if not redis_url.startswith("unix://"):
        return None
    return Path(urlsplit(redis_url).path)
