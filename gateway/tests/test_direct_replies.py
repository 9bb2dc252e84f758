"""The gateway's end of direct replies: a worker's frames on the reply socket wake the calls
they answer; a malformed frame closes that worker's connection and wakes nobody."""

from __future__ import annotations

import asyncio
import shutil
import socket
import tempfile
from pathlib import Path

from brass._direct import frame
from brass_gateway.broker import _DirectReplies


def test_frames_are_delivered_and_a_malformed_one_closes_the_connection():
    folder = Path(tempfile.mkdtemp(prefix="brg-", dir="/tmp"))
    path = folder / ".replies-gw-t.sock"
    delivered: list[tuple] = []

    async def scenario() -> bool:
        loop = asyncio.get_running_loop()
        server = await loop.create_unix_server(
            lambda: _DirectReplies(lambda *reply: delivered.append(reply)), str(path))
        worker = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        worker.setblocking(False)
        await loop.sock_connect(worker, str(path))
        whole = frame("r1", 200, b"body", "") + frame("r2", 503, b"", "file1")
        await loop.sock_sendall(worker, whole[:5])
        await loop.sock_sendall(worker, whole[5:] + (9).to_bytes(4, "big") + b"\xc1" * 9)
        closed = await asyncio.wait_for(loop.sock_recv(worker, 1), 10)  # b"": closed
        worker.close()
        server.close()
        return closed == b""

    try:
        assert asyncio.run(scenario())
        assert delivered == [("r1", 200, b"body", None), ("r2", 503, None, "file1")]
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_a_direct_reply_answers_only_a_call_whose_request_named_the_socket():
    from brass_gateway.broker import Broker, Reply

    async def scenario() -> tuple[bool, Reply]:
        broker = Broker(None, "gw-t", "redis://unused", Path("/tmp/unused.sock"))
        loop = asyncio.get_running_loop()
        chosen, direct = loop.create_future(), loop.create_future()
        broker.waiting.update({"client-chosen-1": chosen, "a1b2c3": direct})
        broker._direct_ids.add("a1b2c3")
        broker._deliver_direct("client-chosen-1", 200, b"forged", None)
        broker._deliver_direct("a1b2c3", 200, b"real", None)
        return chosen.done(), direct.result()

    forged_taken, reply = asyncio.run(scenario())
    assert not forged_taken
    assert reply == Reply(200, b"real", None)
