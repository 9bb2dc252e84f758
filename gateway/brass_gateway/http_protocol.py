"""The gateway's HTTP protocol: uvicorn's httptools protocol, plus a way for a request to take
its body straight from the parser.

uvicorn hands a body to the application by appending each parsed piece to a buffer, copying
the buffer into a new ``bytes`` for every ``receive()``, and pausing the socket whenever more
than 64 KB wait: for a 4.6 MB body that is two more copies of it, about forty buffers of
256 KB allocated and faulted in, and a task wake-up per piece. A large binary call body goes
to a payload file anyway, so the application may instead attach a sink (the ASGI extension
``BODY_SINK`` in the scope): from then on the parser's pieces are written to it as they are
parsed, reading is never paused for them, and ``receive()`` returns once the body is complete.
Requests without a sink, and servers without this protocol, work as before.

It also sends a response's head together with the first piece of its body: uvicorn writes
each with a syscall of its own, so a small response left as two TCP segments.

And it writes a body mapped from a payload file so that the file is done with when the
application's send returns: an application that finds the ASGI extension ``MAPPED_BODY`` in
the scope may send a ``MappedBody``. What the socket takes at once is written from the
mapping; a rest of up to ``COPIED_REST`` bytes is copied for the transport. Handed to the
transport itself, the rest of the mapping would stay in use until a slow client has read
it, and a payload file kept for reuse (``payload_pool``) must not be written over while it
is. (``sendfile`` from the file was tried as well: it halves the gateway's write of a 4.6 MB
reply, 1.7 → 0.8 ms, but the client then took 1–4 ms longer to receive it on loopback.)
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

BODY_SINK = "brass.body_sink"
MAPPED_BODY = "brass.mapped_body"
COPIED_REST = 1 << 20  # of a mapped body that the socket did not take at once


class MappedBody:
    """A response body that is a payload file's mapping (``view``). ``rest`` is the view
    of what went to the transport uncopied, if anything: the mapping is in use until the
    transport has written it (closing the mapping raises ``BufferError`` until then)."""

    __slots__ = ("rest", "view")

    def __init__(self, view: memoryview) -> None:
        self.view = view
        self.rest: memoryview | None = None

    def __len__(self) -> int:
        return len(self.view)


class BodySink:
    """Where the rest of a request body goes: ``write`` gets each piece. The first error it
    raises is kept and later pieces are dropped: the body is still read to its end (so the
    connection stays usable), and the request raises the error then."""

    def __init__(self, write: Callable[[bytes], None]) -> None:
        self.write = write
        self.error: Exception | None = None

    def __call__(self, piece: bytes) -> None:
        if self.error is not None:
            return
        try:
            self.write(piece)
        except Exception as exc:
            self.error = exc


class HeadWithBody:
    """A response's view of its connection: the first write (the head) waits for the next
    one, its body, and both go out in one ``writelines``. A head whose body has not come by
    the end of the event loop's iteration goes out alone; ``close`` sends it first."""

    def __init__(self, transport: asyncio.Transport, loop: asyncio.AbstractEventLoop) -> None:
        self._transport, self._loop = transport, loop
        self._head: Any = None
        self._first = True

    def write(self, data: Any) -> None:
        if isinstance(data, MappedBody):
            self._first = False
            self._flush()
            self._send_mapped(data)
        elif self._first:
            self._first = False
            self._head = data
            self._loop.call_soon(self._flush)
        elif self._head is not None:
            head, self._head = self._head, None
            self._transport.writelines([head, data])
        else:
            self._transport.write(data)

    def _send_mapped(self, body: MappedBody) -> None:
        """What the socket takes now, written from the mapping when nothing is queued
        before it; the rest through the transport, copied if small."""
        sent, size, view = 0, len(body), body.view
        sock = self._transport.get_extra_info("socket")
        if (sock is not None and self._transport.get_extra_info("sslcontext") is None
                and self._transport.get_write_buffer_size() == 0):  # (TLS: not the socket)
            try:
                while sent < size:
                    n = os.write(sock.fileno(), view[sent:])
                    if n == 0:
                        break
                    sent += n
            except OSError:  # the socket is full (or gone: the transport's write says so)
                pass
        if sent < size:
            rest = view[sent:]
            if size - sent <= COPIED_REST:  # copied, the file is done with at once
                data = bytes(rest)
                rest.release()
                self._transport.write(data)
            else:
                body.rest = rest
                self._transport.write(rest)

    def _flush(self) -> None:
        if self._head is not None:
            head, self._head = self._head, None
            self._transport.write(head)

    def close(self) -> None:
        self._flush()
        self._transport.close()

    def is_closing(self) -> bool:
        return self._transport.is_closing()


class GatewayHttpProtocol(HttpToolsProtocol):
    def on_headers_complete(self) -> None:
        super().on_headers_complete()
        cycle = self.cycle
        if cycle is not None and cycle.scope is self.scope:  # not an upgrade
            cycle.transport = HeadWithBody(self.transport, self.loop)  # type: ignore[assignment]
            extensions: dict[str, Any] = self.scope.setdefault("extensions", {})  # type: ignore[assignment]
            extensions[BODY_SINK] = lambda sink: self._attach(cycle, sink)
            extensions[MAPPED_BODY] = MappedBody

    def _attach(self, cycle: Any, sink: BodySink) -> None:
        """Send the rest of ``cycle``'s body to ``sink``, starting with what is buffered."""
        if cycle.body:
            buffered, cycle.body = bytes(cycle.body), bytearray()
            sink(buffered)
        cycle.brass_sink = sink
        self.flow.resume_reading()

    def on_body(self, body: bytes) -> None:
        sink = getattr(self.cycle, "brass_sink", None)
        if sink is None or self.cycle.response_complete:
            super().on_body(body)
            return
        sink(body)
