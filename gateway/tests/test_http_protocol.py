"""The gateway's HTTP protocol (``brass_gateway.http_protocol``) under a real uvicorn server:
a body sink gets the whole body in order, also what was buffered before it was attached;
requests without one read their body as before; the connection stays usable for the next
request (pipelined too) and after a sink that failed; a body mapped from a file arrives whole,
also when the socket takes only part of it at once."""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import socket
import threading
from collections.abc import Iterator
from typing import Any

import pytest
import uvicorn

from brass_gateway.http_protocol import (
    BODY_SINK,
    MAPPED_BODY,
    BodySink,
    GatewayHttpProtocol,
    HeadWithBody,
)

SENT: dict[str, Any] = {}  # what the last /file request saw once its body was sent


async def _send_file(scope: dict[str, Any], send: Any) -> None:
    """Sends the file named by the query string as a ``MappedBody``."""
    import mmap

    path = scope["query_string"].decode()
    fd = os.open(path, os.O_RDONLY)
    mapped = mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
    view = memoryview(mapped)
    os.close(fd)
    body = scope["extensions"][MAPPED_BODY](view)
    await send({"type": "http.response.start", "status": 200,
                "headers": [(b"content-type", b"application/octet-stream"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
    SENT["rest"] = None if body.rest is None else len(body.rest)
    if body.rest is not None:
        body.rest.release()
    view.release()
    try:
        mapped.close()
    except BufferError:
        SENT["held"] = True  # the transport still holds the part it did not send yet
    else:
        SENT["held"] = False
    SENT["done"].set()


async def _app(scope: dict[str, Any], receive: Any, send: Any) -> None:
    """Answers with what reached the sink and what reached ``receive()``, or ``/file``."""
    if scope["path"] == "/file":
        await _send_file(scope, send)
        return
    pieces: list[bytes] = []
    sink: BodySink | None = None
    if scope["path"] in ("/sink", "/failing"):
        def write(piece: bytes) -> None:
            if scope["path"] == "/failing" and pieces:
                raise OSError("no space left on the payload device")
            pieces.append(piece)

        sink = BodySink(write)
        scope["extensions"][BODY_SINK](sink)
    received = []
    while True:
        message = await receive()
        assert message["type"] == "http.request"
        received.append(message.get("body", b""))
        if not message.get("more_body"):
            break
    sunk, came = b"".join(pieces), b"".join(received)
    answer = json.dumps({"sunk": len(sunk), "received": len(came),
                         "digest": hashlib.sha256(sunk or came).hexdigest(),
                         "error": str(sink.error) if sink and sink.error else None}).encode()
    await send({"type": "http.response.start", "status": 200,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(answer)).encode())]})
    await send({"type": "http.response.body", "body": answer})


@pytest.fixture(scope="module")
def port() -> Iterator[int]:
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    config = uvicorn.Config(_app, loop="uvloop", http=GatewayHttpProtocol, lifespan="off",
                            log_level="warning", access_log=False)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        for _ in range(2000):  # up to 20 s for the server to come up
            if server.started:
                break
            threading.Event().wait(0.01)
        assert server.started, "uvicorn did not start"
        yield sock.getsockname()[1]
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        sock.close()


def _request(path: str, body: bytes) -> bytes:
    return (f"POST {path} HTTP/1.1\r\nhost: test\r\ncontent-type: application/octet-stream\r\n"
            f"content-length: {len(body)}\r\n\r\n").encode() + body


def _responses(conn: socket.socket, count: int) -> list[dict[str, Any]]:
    """``count`` responses read from ``conn`` (each with a content-length)."""
    data, out = b"", []
    conn.settimeout(30)
    while len(out) < count:
        head, sep, rest = data.partition(b"\r\n\r\n")
        if sep:
            length = next(int(line.split(b":")[1]) for line in head.split(b"\r\n")
                          if line.lower().startswith(b"content-length"))
            if len(rest) >= length:
                assert head.startswith(b"HTTP/1.1 200"), head
                out.append(json.loads(rest[:length]))
                data = rest[length:]
                continue
        chunk = conn.recv(1 << 16)
        assert chunk, "the server closed the connection"
        data += chunk
    return out


def _exchange(port: int, *requests: tuple[str, bytes]) -> list[dict[str, Any]]:
    """Send ``requests`` on one connection in one write (pipelined), read their answers."""
    with socket.create_connection(("127.0.0.1", port)) as conn:
        conn.sendall(b"".join(_request(path, body) for path, body in requests))
        return _responses(conn, len(requests))


def test_a_sink_gets_the_whole_body_in_order_and_receive_none_of_it(port):
    body = os.urandom(3 * 1024 * 1024 + 17)
    (answer,) = _exchange(port, ("/sink", body))
    assert answer == {"sunk": len(body), "received": 0, "error": None,
                      "digest": hashlib.sha256(body).hexdigest()}


def test_a_small_body_parsed_before_the_app_runs_reaches_the_sink(port):
    # Headers and body arrive in one read: the body is parsed, and buffered, before the
    # application has attached its sink.
    body = os.urandom(20_000)
    (answer,) = _exchange(port, ("/sink", body))
    assert (answer["sunk"], answer["received"]) == (len(body), 0)
    assert answer["digest"] == hashlib.sha256(body).hexdigest()


def test_without_a_sink_the_body_comes_through_receive(port):
    body = os.urandom(2 * 1024 * 1024)
    (answer,) = _exchange(port, ("/plain", body))
    assert (answer["sunk"], answer["received"]) == (0, len(body))
    assert answer["digest"] == hashlib.sha256(body).hexdigest()


def test_pipelined_requests_after_a_sink_are_parsed_as_requests(port):
    first, second, third = os.urandom(700_000), os.urandom(5_000), os.urandom(900_000)
    answers = _exchange(port, ("/sink", first), ("/plain", second), ("/sink", third))
    assert [a["digest"] for a in answers] == [hashlib.sha256(b).hexdigest()
                                              for b in (first, second, third)]
    assert [a["sunk"] for a in answers] == [len(first), 0, len(third)]


def test_a_failing_sink_reads_the_body_to_its_end_and_keeps_the_connection(port):
    body = os.urandom(2 * 1024 * 1024)
    failed, after = _exchange(port, ("/failing", body), ("/sink", b"next"))
    assert failed["error"] == "no space left on the payload device"
    assert failed["received"] == 0  # the rest of the body was dropped, not handed on
    assert after == {"sunk": 4, "received": 0, "error": None,
                     "digest": hashlib.sha256(b"next").hexdigest()}


def test_a_client_that_waits_for_100_continue_gets_it_and_its_body_reaches_the_sink(port):
    # curl sends "Expect: 100-continue" for bodies over 1 MB and waits for the interim
    # response before sending the body.
    body = os.urandom(1_500_000)
    head = (f"POST /sink HTTP/1.1\r\nhost: test\r\nexpect: 100-continue\r\n"
            f"content-length: {len(body)}\r\n\r\n").encode()
    with socket.create_connection(("127.0.0.1", port)) as conn:
        conn.settimeout(30)
        conn.sendall(head)
        interim = b""
        while b"\r\n\r\n" not in interim:
            chunk = conn.recv(1024)
            assert chunk, "the server closed the connection"
            interim += chunk
        assert interim.startswith(b"HTTP/1.1 100 Continue\r\n\r\n")
        conn.sendall(body)
        (answer,) = _responses(conn, 1)
    assert (answer["sunk"], answer["received"]) == (len(body), 0)
    assert answer["digest"] == hashlib.sha256(body).hexdigest()


class _Recorder:
    def __init__(self) -> None:
        self.calls: list[tuple[str, list[bytes]]] = []

    def write(self, data: bytes) -> None:
        self.calls.append(("write", [data]))

    def writelines(self, data: list[bytes]) -> None:
        self.calls.append(("writelines", list(data)))

    def close(self) -> None:
        self.calls.append(("close", []))

    def is_closing(self) -> bool:
        return False


def test_a_head_goes_out_with_its_body_or_alone_at_the_end_of_the_iteration():
    async def run() -> list[list[tuple[str, list[bytes]]]]:
        loop = asyncio.get_running_loop()
        together, alone, closed = _Recorder(), _Recorder(), _Recorder()
        response = HeadWithBody(together, loop)  # type: ignore[arg-type]
        response.write(b"head")
        response.write(b"body")
        response.write(b"more")
        late = HeadWithBody(alone, loop)  # type: ignore[arg-type]
        late.write(b"head")
        await asyncio.sleep(0)  # the iteration ends: the head goes alone
        late.write(b"body")
        closing = HeadWithBody(closed, loop)  # type: ignore[arg-type]
        closing.write(b"head")
        closing.close()
        return [together.calls, alone.calls, closed.calls]

    together, alone, closed = asyncio.run(run())
    assert together == [("writelines", [b"head", b"body"]), ("write", [b"more"])]
    assert alone == [("write", [b"head"]), ("write", [b"body"])]
    assert closed == [("write", [b"head"]), ("close", [])]


def _file_request(path: Any) -> bytes:
    return f"GET /file?{path} HTTP/1.1\r\nhost: test\r\n\r\n".encode()


def _raw_response(reader: Any) -> bytes:
    """One response's body, read from ``reader`` (a connection's ``makefile("rb")``)."""
    head = reader.readline()
    assert head.startswith(b"HTTP/1.1 200"), head
    length = None
    while (line := reader.readline()) != b"\r\n":
        if line.lower().startswith(b"content-length"):
            length = int(line.split(b":")[1])
    assert length is not None
    body = reader.read(length)
    assert len(body) == length, "the server closed the connection"
    return body  # type: ignore[no-any-return]


def test_a_file_body_the_socket_cannot_take_at_once_arrives_whole(port, tmp_path):
    # The client reads nothing until the application's send has returned: the socket's
    # buffers (a few MB on loopback) fill, and the rest (over COPIED_REST: not copied) goes
    # through the transport, which holds on to that part of the mapping until it is written.
    content = os.urandom(48 * 1024 * 1024 + 5)
    path = tmp_path / "large"
    path.write_bytes(content)
    SENT.clear()
    SENT["done"] = threading.Event()
    with socket.create_connection(("127.0.0.1", port)) as conn:
        conn.settimeout(60)
        conn.sendall(_file_request(path))
        assert SENT["done"].wait(60), "the application did not finish its send"
        assert 0 < SENT["rest"] < len(content) and SENT["held"]
        received = _raw_response(conn.makefile("rb"))
        assert hashlib.sha256(received).digest() == hashlib.sha256(content).digest()
        conn.sendall(_request("/plain", b"after"))  # the connection is still usable
        (answer,) = _responses(conn, 1)
    assert answer["digest"] == hashlib.sha256(b"after").hexdigest()


def test_file_bodies_of_pipelined_requests_come_in_order(port, tmp_path):
    contents = [os.urandom(n) for n in (300_000, 1, 2_500_000)]
    paths = []
    for i, content in enumerate(contents):
        paths.append(tmp_path / f"f{i}")
        paths[-1].write_bytes(content)
    SENT["done"] = threading.Event()
    with socket.create_connection(("127.0.0.1", port)) as conn:
        conn.settimeout(60)
        conn.sendall(b"".join(_file_request(p) for p in paths))
        reader = conn.makefile("rb")
        assert [_raw_response(reader) for _ in paths] == contents
