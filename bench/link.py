"""An emulated robot link for benchmarks: a TCP proxy on 127.0.0.1 that delays every byte
by a one-way latency and caps each direction's rate, and counts the bytes it carries.

``tc netem`` is the usual tool, but this machine's kernel has no ``sch_netem`` (only
``tbf``), so the link is emulated in user space; at 50 Mbit/s the proxy's own cost is small
against the transfer times it produces.
"""

from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass, field

CHUNK = 64 * 1024


@dataclass
class Direction:
    rate_bytes_s: float
    delay_s: float
    bytes: int = 0
    _free_at: float = field(default=0.0, repr=False)

    def departure(self, size: int) -> float:
        """When ``size`` bytes arriving now have left the link's far end."""
        now = time.monotonic()
        start = max(now, self._free_at)
        self._free_at = start + size / self.rate_bytes_s
        return self._free_at + self.delay_s


class LinkEmulator:
    """``with LinkEmulator(target_port, mbit_s=50, rtt_ms=20) as link:`` → ``link.url``."""

    def __init__(self, target_port: int, mbit_s: float = 50.0, rtt_ms: float = 20.0) -> None:
        self.target_port = target_port
        rate = mbit_s * 1e6 / 8
        self.up = Direction(rate, rtt_ms / 2000)    # client -> server
        self.down = Direction(rate, rtt_ms / 2000)  # server -> client
        self.loop = asyncio.new_event_loop()
        self.port = 0
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def reset_counts(self) -> None:
        self.up.bytes = self.down.bytes = 0

    def __enter__(self) -> LinkEmulator:
        self._thread.start()
        if not self._started.wait(10):
            raise RuntimeError("the link emulator did not start")
        return self

    def __exit__(self, *_: object) -> None:
        asyncio.run_coroutine_threadsafe(self._shutdown(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(10)
        self.loop.close()

    async def _shutdown(self) -> None:
        tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        server = self.loop.run_until_complete(
            asyncio.start_server(self._client, "127.0.0.1", 0))
        self.port = server.sockets[0].getsockname()[1]
        self._started.set()
        self.loop.run_forever()
        server.close()

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.target_port)
            await asyncio.gather(self._pipe(reader, up_writer, self.up),
                                 self._pipe(up_reader, writer, self.down),
                                 return_exceptions=True)
        except asyncio.CancelledError:
            writer.close()  # the emulator is shutting down: drop the connection quietly

    async def _pipe(self, source: asyncio.StreamReader, sink: asyncio.StreamWriter,
                    direction: Direction) -> None:
        queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

        async def deliver() -> None:
            while True:
                due, data = await queue.get()
                if not data:
                    sink.close()
                    return
                await asyncio.sleep(max(0.0, due - time.monotonic()))
                sink.write(data)
                await sink.drain()

        sender = asyncio.create_task(deliver())
        try:
            while data := await source.read(CHUNK):
                direction.bytes += len(data)
                queue.put_nowait((direction.departure(len(data)), data))
            queue.put_nowait((0.0, b""))
            await sender
        finally:
            sender.cancel()
