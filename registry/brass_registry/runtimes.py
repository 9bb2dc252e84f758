"""Runtimes start and stop replicas of a service version. ``ProcessRuntime`` runs each
replica as a local ``python -m brass.worker`` subprocess; the Docker runtime (its own
module) implements the same ``Runtime`` protocol with containers."""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from brass._manifest import RuntimeKind, ServiceManifest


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


def die_with_parent() -> None:
    """Linux: the replica gets SIGTERM if the process that started it dies, even by
    SIGKILL, so no worker outlives its platform."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


class ProcessRuntime:
    kind = RuntimeKind.PROCESS

    def __init__(self, home: Path, redis_url: str, payload_dir: Path | None,
                 visibility_timeout_s: float = 10.0, extra_env: dict[str, str] | None = None):
        self.home = home
        self.redis_url = redis_url
        self.payload_dir = payload_dir
        self.visibility_timeout_s = visibility_timeout_s
        self.extra_env = extra_env or {}
        (home / "logs").mkdir(parents=True, exist_ok=True)

    def start(self, manifest: ServiceManifest) -> Replica:
        service = f"{manifest.qualified_name}@{manifest.version}"
        replica_id = f"{manifest.name}-{secrets.token_hex(3)}"
        log_path = self.home / "logs" / f"{manifest.namespace}.{replica_id}.log"
        command = [sys.executable, "-m", "brass.worker", "--service", service,
                   "--entry", str(manifest.runtime.entry), "--redis", self.redis_url,
                   "--home", str(self.home), "--worker-id", replica_id,
                   "--visibility-timeout", str(self.visibility_timeout_s)]
        if self.payload_dir is not None:
            command += ["--payload-dir", str(self.payload_dir)]
        env = {**os.environ, **self.extra_env, "PYTHONUNBUFFERED": "1"}
        if manifest.runtime.path:
            env["PYTHONPATH"] = os.pathsep.join(
                p for p in (manifest.runtime.path, env.get("PYTHONPATH")) if p)
        with open(log_path, "ab") as log_file:
            process = subprocess.Popen(command, stdout=log_file, stderr=subprocess.STDOUT,
                                       env=env, start_new_session=True,
                                       preexec_fn=die_with_parent)
        return Replica(service, replica_id, process, log_path)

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
