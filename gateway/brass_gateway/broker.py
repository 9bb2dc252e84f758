"""The gateway's side of the broker: requests go onto service streams in batches, and one
dispatcher per gateway process reads this gateway's reply stream and wakes the waiting
calls; workers that share the payload folder answer on this gateway's socket there instead
(``brass._direct``; DESIGN.md, "One call, end to end")."""

from __future__ import annotations

import asyncio
import logging
import os
import stat
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from brass import _keys
from brass._direct import FrameReader, socket_name
from brass._exceptions import DeadlineExceeded, ServiceUnavailable
from brass_registry.autoscaler import WAKE_CHANNEL, scales_from_zero

from .resp import RespConnection

log = logging.getLogger("brass.gateway.broker")
LIVENESS_WINDOW_MS = 3000
LIVENESS_CACHE_S = 0.5
QUEUE_REFRESH_S = 1.0


def _expire(future: asyncio.Future[Any], service: str, request_id: str,
            timeout_s: float) -> None:
    if not future.done():
        future.set_exception(DeadlineExceeded(
            f"{service}: no reply within {timeout_s:g} s (request {request_id}); raise the "
            "timeout or scale the service", request_id=request_id))


def _flat(fields: dict[str, Any]) -> list[Any]:
    return [item for pair in fields.items() for item in pair]


@dataclass
class Reply:
    status: int
    body: bytes | None
    body_ref: str | None


class _DirectReplies(asyncio.Protocol):
    """One worker's connection to this gateway's reply socket."""

    def __init__(self, deliver: Any) -> None:
        self.deliver = deliver
        self.reader = FrameReader()
        self.transport: asyncio.BaseTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        try:
            for reply in self.reader.feed(data):
                self.deliver(*reply)
        except Exception as exc:  # a peer that sends garbage loses its connection, no more
            log.warning("closing a direct reply connection: %s", exc)
            assert self.transport is not None
            self.transport.close()


class Broker:
    def __init__(self, redis: Any, gateway_id: str, redis_url: str,
                 reply_socket: Path | None = None) -> None:
        self.redis = redis
        self.redis_url = redis_url
        # where workers sharing the payload folder answer this gateway's calls directly
        self.reply_socket = reply_socket
        self._reply_socket_name = socket_name(gateway_id) if reply_socket else ""  # relative
        self._reply_server: asyncio.AbstractServer | None = None
        # the calls a reply on the socket may answer: only those whose request named it
        # (random ids of the gateway's own; a client's chosen id could be guessed)
        self._direct_ids: set[str] = set()
        self._sender: RespConnection | None = None
        self.reply_stream = _keys.replies(gateway_id)
        self.waiting: dict[str, asyncio.Future[Reply]] = {}
        self._outbox: list[tuple[tuple[Any, ...], asyncio.Future[Any]]] = []
        self._write_scheduled = False
        self._dispatcher: asyncio.Task[None] | None = None
        self._live: dict[str, float] = {}
        self._watcher: asyncio.Task[None] | None = None
        self.in_flight: dict[str, int] = {}
        self.queue_depth: dict[str, tuple[int, int]] = {}  # service -> (queued, running)

    async def start(self) -> None:
        self._sender = await RespConnection.open(self.redis_url)
        self._dispatcher = asyncio.create_task(self._dispatch())
        self._watcher = asyncio.create_task(self._watch_queues())
        if self.reply_socket is not None:
            await self._listen(self.reply_socket)

    async def _listen(self, path: Path) -> None:
        server = None
        try:
            # The workers' group (worker_user) may enter the folder and connect, but not
            # write there: in the payload folder itself a worker could put its own socket
            # in the gateway's place.
            path.parent.mkdir(exist_ok=True)
            os.chmod(path.parent, stat.S_ISGID | stat.S_IRWXU | stat.S_IXGRP)
            path.unlink(missing_ok=True)
            server = await asyncio.get_running_loop().create_unix_server(
                lambda: _DirectReplies(self._deliver_direct), str(path))
            os.chmod(path, 0o660)
            self._reply_server = server
        except OSError as exc:  # too long a path, a read-only folder: the stream serves
            log.warning("no direct replies on %s (%s); replies come through the stream",
                        path, exc)
            if server is not None:
                server.close()
            self.reply_socket = None

    async def stop(self) -> None:
        for task in (self._dispatcher, self._watcher):
            if task:
                task.cancel()
        if self._reply_server is not None:
            self._reply_server.close()
            assert self.reply_socket is not None
            self.reply_socket.unlink(missing_ok=True)
        if self._sender is not None:
            self._sender.close()
        await self.redis.delete(self.reply_stream)

    async def _watch_queues(self) -> None:
        """Refresh queue depths for /metrics: answered entries are deleted, so a stream's
        length is what waits or runs, and the group's pending count is what runs."""
        prefix = _keys.stream("")
        while True:
            try:
                depths = {}
                async for key in self.redis.scan_iter(match=_keys.stream("*"), count=500):
                    length = await self.redis.xlen(key)
                    pending = (await self.redis.xpending(key, _keys.GROUP))["pending"]
                    depths[key.decode()[len(prefix):]] = (max(length - pending, 0), pending)
                self.queue_depth = depths
            except asyncio.CancelledError:
                raise
            except Exception:
                log.debug("queue depth refresh failed", exc_info=True)
            await asyncio.sleep(QUEUE_REFRESH_S)

    # -- sending
    async def enqueue(self, service: str, fields: dict[str, Any]) -> None:
        """Append a request to ``service``'s stream. Calls arriving in the same event-loop
        iteration go out in one write (a pipeline), with no task per call."""
        loop = asyncio.get_running_loop()
        done: asyncio.Future[Any] = loop.create_future()
        self._outbox.append((("XADD", _keys.stream(service), "*", *_flat(fields)), done))
        if not self._write_scheduled:
            self._write_scheduled = True
            loop.call_soon(self._write_outbox)
        try:
            await done
        except Exception as exc:
            raise ServiceUnavailable(f"the broker did not take the request ({exc}); retry "
                                     "shortly", retry_after=1) from None

    def _write_outbox(self) -> None:
        self._write_scheduled = False
        batch, self._outbox = self._outbox, []
        if not batch:
            return
        sender = self._sender
        if sender is None or sender.closed.is_set():
            asyncio.get_running_loop().create_task(self._reconnect_then_send(batch))
            return
        sender.send([command for command, _ in batch], [done for _, done in batch])

    async def _reconnect_then_send(self, batch: list[tuple[tuple[Any, ...], Any]]) -> None:
        try:
            self._sender = await RespConnection.open(self.redis_url)
            self._sender.send([command for command, _ in batch], [done for _, done in batch])
        except Exception as exc:
            for _, done in batch:
                if not done.done():
                    done.set_exception(exc)

    async def call(self, service: str, request_id: str, fields: dict[str, Any],
                   timeout_s: float) -> Reply:
        """Send a request and wait for its reply (DeadlineExceeded after ``timeout_s``)."""
        loop = asyncio.get_running_loop()
        future: asyncio.Future[Reply] = loop.create_future()
        self.waiting[request_id] = future
        self.in_flight[service] = self.in_flight.get(service, 0) + 1
        timer = loop.call_later(timeout_s, _expire, future, service, request_id, timeout_s)
        fields = {**fields, _keys.F_REPLY_TO: self.reply_stream}
        if self.reply_socket is not None and _keys.F_MAY_REPEAT not in fields:
            # a request the client may send again is answered after its done marker: the
            # stream's reply comes from the finish script itself
            fields[_keys.F_REPLY_SOCKET] = self._reply_socket_name
            self._direct_ids.add(request_id)
        try:
            await self.enqueue(service, fields)
            return await future
        finally:
            timer.cancel()
            self.waiting.pop(request_id, None)
            self._direct_ids.discard(request_id)
            self.in_flight[service] -= 1

    # -- receiving
    async def _dispatch(self) -> None:
        last: Any = "$"
        connection: RespConnection | None = None
        while True:
            try:
                if connection is None or connection.closed.is_set():
                    connection = await RespConnection.open(self.redis_url)
                result = await connection.execute("XREAD", "COUNT", 1000, "BLOCK", 1000,
                                                  "STREAMS", self.reply_stream, last)
            except asyncio.CancelledError:
                if connection is not None:
                    connection.close()
                raise
            except Exception:
                log.warning("reading replies failed; retrying", exc_info=True)
                await asyncio.sleep(0.2)
                continue
            for _, entries in result or []:
                for entry_id, flat in entries:
                    last = entry_id
                    reply = dict(zip(flat[::2], flat[1::2]))
                    self._deliver(reply[b"id"].decode(), int(reply[b"status"]),
                                  reply.get(b"body") or None,
                                  (reply.get(b"body_ref") or b"").decode() or None)
            # Let the woken calls write their responses before the next read wakes Redis,
            # which on a busy host could take the CPU first.
            await asyncio.sleep(0)

    def _deliver_direct(self, rid: str, status: int, body: bytes | None,
                        body_ref: str | None) -> None:
        if rid in self._direct_ids:
            self._deliver(rid, status, body, body_ref)
        elif rid in self.waiting:  # (a late one, after its call gave up, is dropped quietly)
            log.warning("a direct reply for request %s, which was not sent for one, ignored",
                        rid)

    def _deliver(self, rid: str, status: int, body: bytes | None, body_ref: str | None) -> None:
        future = self.waiting.get(rid)
        if future is None or future.done():
            return  # the caller gave up (504) before the reply came, or it came already
        future.set_result(Reply(status, body, body_ref))

    # -- liveness
    async def require_live_worker(self, service: str) -> None:
        """503 with Retry-After when no worker of ``service`` sent a heartbeat lately,
        unless its scaling policy lets it start from zero replicas."""
        now = time.monotonic()
        if self._live.get(service, 0.0) > now:
            return
        since = time.time() * 1000 - LIVENESS_WINDOW_MS
        if await self.redis.zcount(_keys.workers(service), since, "+inf") > 0:
            self._live[service] = now + LIVENESS_CACHE_S
            return
        if await scales_from_zero(self.redis, service):
            # Scaled to zero while idle: the call waits in the stream (bounded by its
            # deadline) for the replica the autoscaler starts on this wake-up.
            await self.redis.publish(WAKE_CHANNEL, service)
            log.info("%s has no replica: cold start requested", service)
            return
        raise ServiceUnavailable(f"{service} has no live worker; start one (brass_load_service"
                                 " --replicas N) or retry shortly", retry_after=1)
