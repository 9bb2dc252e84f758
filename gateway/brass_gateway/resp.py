"""A lean asyncio Redis connection for the gateway's hot path (hiredis parses and packs).

Each call through the gateway costs one stream append and one reply read. Through
redis-py's asyncio client each command costs about as much CPU as the whole FastAPI request
(connection pool, retries, timeouts, response callbacks, all in Python); here it is a
packed write and a parsed read. Everything off the hot path still uses redis-py.
"""

from __future__ import annotations

import asyncio
from collections import deque
from typing import Any

import hiredis

from brass._resp import RedisAddress


class RedisConnectionLost(ConnectionError):
    """The connection closed with commands still waiting for their replies."""


class RespConnection(asyncio.Protocol):
    """One Redis connection; commands are answered in the order they were sent."""

    def __init__(self) -> None:
        self.reader = hiredis.Reader()
        self.waiting: deque[asyncio.Future[Any]] = deque()
        self.transport: asyncio.Transport | None = None
        self.closed = asyncio.Event()

    @classmethod
    async def open(cls, url: str) -> RespConnection:
        """Connect to ``redis://[:password@]host:port/db`` or ``unix:///path?db=N``."""
        address = RedisAddress.parse(url)
        loop = asyncio.get_running_loop()
        if address.unix_path is not None:
            _, connection = await loop.create_unix_connection(cls, address.unix_path)
        else:
            _, connection = await loop.create_connection(cls, address.host, address.port)
        for command in address.handshake():
            await connection.execute(*command)
        return connection

    # -- asyncio.Protocol
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def data_received(self, data: bytes) -> None:
        self.reader.feed(data)
        while (reply := self.reader.gets()) is not False:
            future = self.waiting.popleft()
            if future.done():
                continue
            if isinstance(reply, hiredis.ReplyError):
                future.set_exception(reply)
            else:
                future.set_result(reply)

    def connection_lost(self, exc: Exception | None) -> None:
        self.closed.set()
        while self.waiting:
            future = self.waiting.popleft()
            if not future.done():
                future.set_exception(RedisConnectionLost(f"redis connection lost ({exc})"))

    # -- commands
    def send(self, commands: list[tuple[Any, ...]],
             futures: list[asyncio.Future[Any]] | None = None) -> list[asyncio.Future[Any]]:
        """Write ``commands`` in one go; one future per reply (made here, or given)."""
        if self.transport is None or self.closed.is_set():
            raise RedisConnectionLost("redis connection is closed")
        if futures is None:
            loop = asyncio.get_running_loop()
            futures = [loop.create_future() for _ in commands]
        self.waiting.extend(futures)
        self.transport.write(b"".join(hiredis.pack_command(c) for c in commands))
        return futures

    async def execute(self, *command: Any) -> Any:
        return await self.send([command])[0]

    async def pipeline(self, commands: list[tuple[Any, ...]]) -> list[Any]:
        return list(await asyncio.gather(*self.send(commands), return_exceptions=True))

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
