"""Lean Redis connections for the hot loops: hiredis packs the commands and parses the
replies, and nothing else runs in between.

Every call costs the worker one round trip (its replies written, the next requests read).
Through redis-py's pipeline that round trip took 175-195 µs here, against 95-105 µs on a
plain socket: the pipeline object, the connection pool and the response callbacks (which
turn every stream entry into a dict) are Python on the call's critical path. The gateway's
asyncio connection (``brass_gateway.resp``) shares the address parsing.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, unquote, urlparse

import hiredis


@dataclass(frozen=True)
class RedisAddress:
    unix_path: str | None  # else host and port
    host: str
    port: int
    username: str | None
    password: str | None
    db: str

    @classmethod
    def parse(cls, url: str) -> RedisAddress:
        """``redis://[user:password@]host:port/db`` or ``unix://[user:password@]/path?db=N``
        (what ``brass up`` and the runtimes hand out)."""
        parsed = urlparse(url)
        if parsed.scheme == "unix":
            path, host, port = unquote(parsed.path), "", 0
            db = parse_qs(parsed.query).get("db", ["0"])[0]
        elif parsed.scheme == "redis":
            path, host, port = None, parsed.hostname or "127.0.0.1", parsed.port or 6379
            db = (parsed.path or "/0").lstrip("/") or "0"
        else:
            raise ValueError(f"redis URL {url!r}: expected redis:// or unix://")
        return cls(path, host, port, unquote(parsed.username) if parsed.username else None,
                   unquote(parsed.password) if parsed.password else None, db)

    def handshake(self) -> list[tuple[Any, ...]]:
        """The commands a new connection sends first."""
        commands: list[tuple[Any, ...]] = []
        if self.password:
            commands.append(("AUTH", *([self.username] if self.username else []),
                             self.password))
        if self.db != "0":
            commands.append(("SELECT", self.db))
        return commands


class RespClient:
    """One blocking Redis connection, opened on first use and again after it failed.
    ``execute`` sends commands in one write and returns their replies in order; a command
    that Redis refused is a ``hiredis.ReplyError`` among them (not raised). A lost
    connection raises ``ConnectionError``."""

    def __init__(self, url: str, timeout_s: float) -> None:
        self.address = RedisAddress.parse(url)
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._reader = hiredis.Reader()

    def execute(self, commands: list[tuple[Any, ...]],
                sent: Callable[[], object] | None = None) -> list[Any]:
        """The replies of ``commands``; ``sent`` is called once they are written, before the
        replies are waited for."""
        sock = self._sock or self._connect()
        try:
            sock.sendall(b"".join(hiredis.pack_command(c) for c in commands))
            if sent is not None:
                sent()
            return self._read(sock, len(commands))
        except OSError as exc:
            self.close()
            raise ConnectionError(f"redis connection lost ({exc})") from exc

    def _connect(self) -> socket.socket:
        address = self.address
        try:
            if address.unix_path is not None:
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                sock.settimeout(self.timeout_s)
                sock.connect(address.unix_path)
            else:
                sock = socket.create_connection((address.host, address.port), self.timeout_s)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except OSError as exc:
            raise ConnectionError(f"cannot reach redis ({exc})") from exc
        self._sock, self._reader = sock, hiredis.Reader()
        handshake = address.handshake()
        if handshake:
            for reply in self.execute(handshake):
                if isinstance(reply, hiredis.ReplyError):
                    self.close()
                    raise ConnectionError(f"redis refused the connection: {reply}")
        return sock

    def _read(self, sock: socket.socket, count: int) -> list[Any]:
        replies: list[Any] = []
        while len(replies) < count:
            reply = self._reader.gets()
            if reply is False:
                data = sock.recv(1 << 16)
                if not data:
                    raise ConnectionResetError("redis closed the connection")
                self._reader.feed(data)
                continue
            replies.append(reply)
        return replies

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
