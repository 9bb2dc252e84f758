"""Gateway settings, read once from the environment."""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from brass._config import BrassHome
from brass._direct import socket_name


@dataclass(frozen=True)
class GatewaySettings:
    redis_url: str
    home: Path
    payload_dir: Path | None = None          # None: large payloads through Redis
    max_body_bytes: int = 256 * 1024 * 1024
    default_timeout_s: float = 60.0
    max_timeout_s: float = 3600.0
    allow_anonymous: bool = False
    rate_per_s: float = 1000.0      # calls per second per token (0: unlimited; admins exempt)
    rate_burst: float = 2000.0
    max_queue: int = 10_000         # waiting requests per service version before 503
    # Set when workers run as other users (the platform runs as root): the gateway builds a
    # read-only mapping's tree in this worker cache before handing the call on, because the
    # kernel lets only the blobs' owner hard-link them (fs.protected_hardlinks).
    materialize_cache: Path | None = None
    # Same-host dataset transfers by file descriptor (brass_registry.local_transfer); off,
    # clients on this machine push and pull over HTTP like any other.
    transfer_socket: bool = True
    # Workers that share the payload folder answer on this gateway's socket there
    # (brass._direct); off, every reply comes through the gateway's reply stream.
    direct_replies: bool = True
    gateway_id: str = field(default_factory=lambda: f"gw-{os.getpid()}-{secrets.token_hex(3)}")

    @classmethod
    def from_env(cls, **overrides: object) -> GatewaySettings:
        home = BrassHome.from_env().root
        values: dict[str, object] = {
            "redis_url": os.environ.get("BRASS_REDIS_URL", "redis://127.0.0.1:6379/0"),
            "home": home,
            "max_body_bytes": int(os.environ.get("BRASS_MAX_BODY_BYTES", 256 * 1024 * 1024)),
            "default_timeout_s": float(os.environ.get("BRASS_DEFAULT_TIMEOUT_S", 60)),
            "allow_anonymous": os.environ.get("BRASS_ALLOW_ANONYMOUS", "") == "1",
            "max_timeout_s": float(os.environ.get("BRASS_MAX_TIMEOUT_S", 3600)),
            "rate_per_s": float(os.environ.get("BRASS_RATE_PER_S", 1000)),
            "rate_burst": float(os.environ.get("BRASS_RATE_BURST", 2000)),
            "max_queue": int(os.environ.get("BRASS_MAX_QUEUE", 10_000)),
            "transfer_socket": os.environ.get("BRASS_TRANSFER_SOCKET", "1") != "0",
            "direct_replies": os.environ.get("BRASS_DIRECT_REPLIES", "1") != "0",
        }
        if os.environ.get("BRASS_PAYLOAD_DIR"):
            values["payload_dir"] = Path(os.environ["BRASS_PAYLOAD_DIR"])
        if os.environ.get("BRASS_GATEWAY_MATERIALIZE"):
            values["materialize_cache"] = Path(os.environ["BRASS_GATEWAY_MATERIALIZE"])
        values.update(overrides)
        return cls(**values)  # type: ignore[arg-type]

    @property
    def reply_socket(self) -> Path | None:
        """Where the workers answer this gateway directly (None: through the stream)."""
        if self.payload_dir is None or not self.direct_replies:
            return None
        try:
            return self.payload_dir / socket_name(self.gateway_id)
        except ValueError:  # an operator's gateway id that is no file name
            return None
