"""The Docker runtime: each replica of a service version is a container of the version's
image running ``python -m brass.worker``, started and stopped through the Docker Engine API
(the ``Runtime`` protocol of ``runtimes.py``, like local processes).

What a replica container gets, and why:

- **Limits.** CPUs (``nano_cpus``) and memory from ``ReplicaLimits``, a pids limit, and
  ``OMP_NUM_THREADS`` matching its CPUs, so numerical libraries do not oversubscribe.
- **Least privilege.** Never privileged; every capability dropped; ``no-new-privileges``;
  a read-only root file system with a tmpfs ``/tmp`` (the base image compiles bytecode at
  build time); the host user's uid, so files it writes into the shared folders belong to
  the platform; docker-init as PID 1 to reap what a wrapped program leaves behind.
- **The broker.** With ``brass up``'s Redis on a unix socket, the socket's folder is
  bind-mounted and the container has no network at all (``network_mode=none``): service
  code can reach the broker and nothing else. With Redis on TCP (compose, or
  ``BRASS_REDIS_URL``), containers join the Docker network ``network`` and use
  ``container_redis_url``.
- **Data.** The payload folder (``/dev/shm/brass-*``) at the same path, the dataset store
  and the dataset cache of the Brass home, nothing else of it (not the token).
- **Logs.** ``docker logs``; when a replica is stopped or found dead its log is saved to
  ``<home>/logs/<ns>.<replica>.log`` before the container is removed (``brass logs``).

Containers are labelled ``brass.platform`` (one id per Brass home), ``brass.service`` and
``brass.replica``; a new runtime removes what a platform of the same home left behind.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from brass._docker_cli import LABEL_ENTRY, DockerUnavailable, docker_client
from brass._exceptions import ServiceUnavailable
from brass._manifest import RuntimeKind, ServiceManifest

from .runtimes import Replica

if TYPE_CHECKING:
    from .acl import RedisAcl
    from .worker_user import WorkerAccounts

log = logging.getLogger("brass.docker")
CONTAINER_HOME = "/brass/home"
CONTAINER_REDIS_DIR = "/run/brass-redis"
GATEWAY_SOCKET = "gateway.sock"   # in the Redis socket's folder
LABEL_PLATFORM = "brass.platform"
LABEL_SERVICE = "brass.service"
LABEL_REPLICA = "brass.replica"


@dataclass(frozen=True)
class ReplicaLimits:
    """Resources of one replica container."""

    cpus: float = 1.0
    memory: str = "2g"
    pids: int = 512

    @classmethod
    def from_env(cls) -> ReplicaLimits:
        return cls(cpus=float(os.environ.get("BRASS_DOCKER_CPUS", "1")),
                   memory=os.environ.get("BRASS_DOCKER_MEMORY", "2g"),
                   pids=int(os.environ.get("BRASS_DOCKER_PIDS", "512")))


@dataclass(frozen=True)
class DockerRuntimeConfig:
    home: Path
    redis_url: str                          # as this host reaches it
    payload_dir: Path | None
    visibility_timeout_s: float = 10.0
    network: str | None = None              # a Docker network for replicas (Redis on TCP)
    container_redis_url: str | None = None  # Redis as containers reach it on ``network``
    limits: ReplicaLimits = field(default_factory=ReplicaLimits)
    extra_env: dict[str, str] = field(default_factory=dict)
    # The local workers' group (worker_user.py), so replicas write where they do.
    extra_groups: tuple[int, ...] = ()

    @property
    def platform_id(self) -> str:
        return hashlib.sha256(str(self.home.resolve()).encode()).hexdigest()[:12]

    @classmethod
    def from_env(cls, home: Path, redis_url: str, payload_dir: Path | None,
                 visibility_timeout_s: float) -> DockerRuntimeConfig:
        return cls(home, redis_url, payload_dir, visibility_timeout_s,
                   network=os.environ.get("BRASS_DOCKER_NETWORK") or None,
                   container_redis_url=os.environ.get("BRASS_DOCKER_REDIS_URL") or None,
                   limits=ReplicaLimits.from_env())


class ContainerHandle:
    """A replica's container, as the controller sees it."""

    def __init__(self, container: Any) -> None:
        self.container = container

    def alive(self) -> bool:
        from docker.errors import NotFound

        try:
            self.container.reload()
        except NotFound:
            return False
        return self.container.status in ("created", "running")

    def terminate(self) -> None:
        from docker.errors import APIError

        try:
            self.container.kill(signal="SIGTERM")
        except APIError:
            pass  # already gone or stopped


class DockerRuntime:
    kind = RuntimeKind.DOCKER

    def __init__(self, config: DockerRuntimeConfig, client: Any = None,
                 acl: RedisAcl | None = None, accounts: WorkerAccounts | None = None) -> None:
        self.config = config
        self._client = client
        self.acl = acl              # each service version's own Redis user (acl.py)
        self.accounts = accounts    # each service version's own uid (worker_user.py)
        (config.home / "logs").mkdir(parents=True, exist_ok=True)

    @property
    def client(self) -> Any:
        """The engine, connected on first use: ``brass up`` starts without Docker."""
        if self._client is None:
            try:
                self._client = docker_client()
            except DockerUnavailable as exc:
                raise ServiceUnavailable(f"cannot start Docker replicas: {exc.message}",
                                         retry_after=5) from None
            self.remove_leftovers()
        return self._client

    # -- the Runtime protocol
    def start(self, manifest: ServiceManifest) -> Replica:
        service = f"{manifest.qualified_name}@{manifest.version}"
        replica_id = f"{manifest.name}-{secrets.token_hex(3)}"
        image = str(manifest.runtime.image)
        entry = manifest.runtime.entry or self._entry_label(image)
        command = ["python", "-m", "brass.worker", "--service", service, "--entry", entry,
                   "--home", CONTAINER_HOME, "--worker-id", replica_id,
                   "--visibility-timeout", str(self.config.visibility_timeout_s)]
        if self.config.payload_dir is not None:
            command += ["--payload-dir", str(self.config.payload_dir)]
        redis_url = self._container_redis_url()
        if self.acl is not None:
            redis_url = self.acl.worker_url(redis_url, service)
        environment = {**self._environment(), "BRASS_WORKER_REDIS_URL": redis_url}
        if self._gateway_socket() is not None:  # its own calls go through the gateway
            environment["BRASS_GATEWAY_URL"] = f"unix://{CONTAINER_REDIS_DIR}/{GATEWAY_SOCKET}"
        account = self.accounts.for_service(service) if self.accounts else None
        user = f"{account.uid}:{account.gid}" if account else f"{os.getuid()}:{os.getgid()}"
        container = self.client.containers.run(
            image, command, detach=True, name=f"brass-{self.config.platform_id}-{replica_id}",
            labels={LABEL_PLATFORM: self.config.platform_id, LABEL_SERVICE: service,
                    LABEL_REPLICA: replica_id},
            environment=environment, user=user, volumes=self._volumes(), **self._groups(),
            **self._network(manifest), **self._confinement())
        log.info("started container %s (%s) for %s", container.short_id, replica_id, service)
        return Replica(service, replica_id, log_path=self._log_path(manifest.namespace,
                                                                    replica_id),
                       handle=ContainerHandle(container))

    def stop(self, replica: Replica, timeout_s: float = 10.0) -> None:
        from docker.errors import NotFound

        if not isinstance(replica.handle, ContainerHandle):
            return
        container = replica.handle.container
        try:
            container.stop(timeout=max(1, math.ceil(timeout_s)))
            self._save_log(container, replica.log_path)
            container.remove(force=True)
        except NotFound:
            pass  # removed by someone else

    # -- housekeeping
    def containers(self, service: str | None = None) -> list[Any]:
        """This platform's replica containers (of ``service``), running or not."""
        labels = [f"{LABEL_PLATFORM}={self.config.platform_id}"]
        if service:
            labels.append(f"{LABEL_SERVICE}={service}")
        return list(self.client.containers.list(all=True, filters={"label": labels}))

    def remove_leftovers(self) -> int:
        """Remove containers a platform of this home left (it was killed, say)."""
        assert self._client is not None
        leftovers = self._client.containers.list(
            all=True, filters={"label": f"{LABEL_PLATFORM}={self.config.platform_id}"})
        for container in leftovers:
            log.warning("removing leftover replica container %s", container.name)
            container.remove(force=True)
        return len(leftovers)

    def close(self) -> None:
        """Remove every container of this platform (``brass up`` is stopping)."""
        if self._client is not None:
            for container in self.containers():
                container.remove(force=True)

    # -- container settings
    def _entry_label(self, image: str) -> str:
        entry = (self.client.images.get(image).labels or {}).get(LABEL_ENTRY)
        if not entry:
            raise ServiceUnavailable(f"image {image} names no service class (label "
                                     f"{LABEL_ENTRY}); rebuild it with brass_build_docker")
        return str(entry)

    def _container_redis_url(self) -> str:
        if self.config.container_redis_url:
            return self.config.container_redis_url
        if self.config.redis_url.startswith("unix://"):
            credentials = urlsplit(self.config.redis_url).netloc  # the platform's password
            return f"unix://{credentials}{CONTAINER_REDIS_DIR}/{Path(self._socket_path()).name}"
        raise ServiceUnavailable(
            f"containers cannot reach Redis at {self.config.redis_url}: set "
            "BRASS_DOCKER_REDIS_URL to its address on the Docker network BRASS_DOCKER_NETWORK, "
            "or let brass up run its own Redis (a unix socket containers share)")

    def _socket_path(self) -> str:
        return urlsplit(self.config.redis_url).path

    def _volumes(self) -> dict[str, dict[str, str]]:
        home = self.config.home
        for folder in (home / "datasets", home / "cache" / "datasets"):
            folder.mkdir(parents=True, exist_ok=True)
        volumes = {str(home / "datasets"): {"bind": f"{CONTAINER_HOME}/datasets", "mode": "rw"},
                   str(home / "cache" / "datasets"): {
                       "bind": f"{CONTAINER_HOME}/cache/datasets", "mode": "rw"}}
        if self.config.payload_dir is not None:
            self.config.payload_dir.mkdir(parents=True, exist_ok=True)
            volumes[str(self.config.payload_dir)] = {"bind": str(self.config.payload_dir),
                                                     "mode": "rw"}
        if self.config.redis_url.startswith("unix://") and not self.config.container_redis_url:
            volumes[str(Path(self._socket_path()).parent)] = {"bind": CONTAINER_REDIS_DIR,
                                                             "mode": "rw"}
        return volumes

    def _gateway_socket(self) -> Path | None:
        """The gateway's unix socket beside the Redis socket (``brass up`` opens one), which
        containers reach through the same mounted folder."""
        if not self.config.redis_url.startswith("unix://") or self.config.container_redis_url:
            return None
        path = Path(self._socket_path()).parent / GATEWAY_SOCKET
        return path if path.exists() else None

    def _groups(self) -> dict[str, Any]:
        return {"group_add": [str(g) for g in self.config.extra_groups]} \
            if self.config.extra_groups else {}

    def _network(self, manifest: ServiceManifest) -> dict[str, Any]:
        """No network, unless the platform puts replicas on one (Redis over TCP) or the
        manifest asks for one (Docker's default bridge)."""
        if self.config.network:
            return {"network": self.config.network}
        return {"network_mode": "bridge" if manifest.runtime.network else "none"}

    def _confinement(self) -> dict[str, Any]:
        limits = self.config.limits
        return {"nano_cpus": int(limits.cpus * 1e9), "mem_limit": limits.memory,
                "pids_limit": limits.pids, "read_only": True,
                "tmpfs": {"/tmp": "rw,nosuid,nodev,size=512m"}, "cap_drop": ["ALL"],
                "security_opt": ["no-new-privileges"], "privileged": False, "init": True,
                "log_config": {"type": "json-file",
                               "config": {"max-size": "10m", "max-file": "3"}}}

    def _environment(self) -> dict[str, str]:
        threads = str(max(1, math.floor(self.config.limits.cpus)))
        return {"OMP_NUM_THREADS": threads, "OPENBLAS_NUM_THREADS": threads,
                "MKL_NUM_THREADS": threads, "PYTHONUNBUFFERED": "1", "HOME": "/tmp",
                "BRASS_VISIBILITY_TIMEOUT": str(self.config.visibility_timeout_s),
                **self.config.extra_env}

    def _log_path(self, namespace: str, replica_id: str) -> Path:
        return self.config.home / "logs" / f"{namespace}.{replica_id}.log"

    @staticmethod
    def _save_log(container: Any, path: Path | None) -> None:
        if path is None:
            return
        try:
            path.write_bytes(container.logs(stdout=True, stderr=True))
        except Exception:  # the log is a courtesy; never block a stop on it
            log.warning("could not save the log of %s", container.name, exc_info=True)
