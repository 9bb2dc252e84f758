"""Where things live and how to reach them, from the environment.

``BRASS_HOME`` (default ``~/.brass``) holds the token, the URL of the running platform,
datasets, caches and logs; ``BRASS_URL`` points clients at a gateway; ``BRASS_REDIS_URL`` at
an external Redis; ``BRASS_TOKEN`` overrides the token file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

DEFAULT_PORT = 8470


@dataclass(frozen=True)
class BrassHome:
    root: Path

    @classmethod
    def from_env(cls) -> BrassHome:
        return cls(Path(os.environ.get("BRASS_HOME") or Path.home() / ".brass").expanduser())

    @property
    def token_file(self) -> Path:
        return self.root / "token"

    @property
    def url_file(self) -> Path:
        return self.root / "url"

    @property
    def redis_url_file(self) -> Path:
        return self.root / "redis_url"

    @property
    def pid_file(self) -> Path:
        return self.root / "brass.pid"

    @property
    def datasets(self) -> Path:
        return self.root / "datasets"

    @property
    def cache(self) -> Path:
        return self.root / "cache"

    @property
    def logs(self) -> Path:
        return self.root / "logs"

    def read(self, path: Path) -> str | None:
        try:
            return path.read_text().strip() or None
        except FileNotFoundError:
            return None


def gateway_url(explicit: str | None = None) -> str:
    """The gateway to talk to: an argument, ``BRASS_URL``, the running ``brass up``, or the
    default local port."""
    home = BrassHome.from_env()
    return (explicit or os.environ.get("BRASS_URL") or home.read(home.url_file)
            or f"http://127.0.0.1:{DEFAULT_PORT}").rstrip("/")


def api_token(explicit: str | None = None) -> str | None:
    home = BrassHome.from_env()
    return explicit or os.environ.get("BRASS_TOKEN") or home.read(home.token_file)


def redis_url(explicit: str | None = None) -> str | None:
    home = BrassHome.from_env()
    return explicit or os.environ.get("BRASS_REDIS_URL") or home.read(home.redis_url_file)
