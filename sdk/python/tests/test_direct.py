"""Direct replies (brass._direct): the frames a worker writes to a gateway's socket, and the
fall back to the reply stream whenever that socket cannot take them."""

from __future__ import annotations

import shutil
import socket
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from brass import _direct
from brass._direct import DirectReplies, FrameReader, frame, socket_name


@pytest.fixture
def folder() -> Iterator[Path]:
    path = Path(tempfile.mkdtemp(prefix="brd-", dir="/tmp"))  # unix socket paths are short
    (path / _direct.FOLDER).mkdir()
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def _listen(path: Path) -> socket.socket:
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(path))
    server.listen(1)
    server.settimeout(10)
    return server


def _read_frames(connection: socket.socket, count: int) -> list[tuple]:
    reader, found = FrameReader(), []
    connection.settimeout(10)
    while len(found) < count:
        data = connection.recv(65536)
        assert data, "the connection closed early"
        found += list(reader.feed(data))
    return found


def test_frames_decode_whole_however_the_bytes_are_split():
    frames = frame("r1", 200, b"\x81\xa1a\x01", "") + frame("r2", 500, b"", "abc123")
    for cut in (1, 3, 4, 7, len(frames) - 1):
        reader = FrameReader()
        got = list(reader.feed(frames[:cut])) + list(reader.feed(frames[cut:]))
        assert got == [("r1", 200, b"\x81\xa1a\x01", None), ("r2", 500, None, "abc123")]
        assert not reader.buffer


@pytest.mark.parametrize("data", [
    (_direct.MAX_FRAME + 1).to_bytes(4, "big"),            # a length past the limit
    (3).to_bytes(4, "big") + b"\xc1\xc1\xc1",              # not msgpack
    frame("r", 200, b"", "")[:4] + b"\x93\xa1r\xcc\xc8\xc0",  # three fields, not four
    (8).to_bytes(4, "big") + b"\x94\xa1r\xcc\xc8\xce\x80\x00\x00\x00\xa0",  # an int body
    (14).to_bytes(4, "big") + b"\x94\xa1r\xcf" + b"\xff" * 8 + b"\xc4\x00\xa0",  # status 2**64-1
])
def test_a_malformed_frame_is_an_error_not_a_reply(data):
    reader = FrameReader()
    with pytest.raises(ValueError, match="frame"):
        list(reader.feed(frame("ok", 200, b"", "") + data + b"\x00" * 8))


def test_socket_names_are_file_names_in_the_payload_folder():
    assert socket_name("gw-123-abc") == ".replies/gw-123-abc.sock"
    with pytest.raises(ValueError, match="gateway id"):
        socket_name("../../etc/x")


def test_frames_reach_a_listening_gateway_socket(folder):
    name = socket_name("gw-1-a")
    server = _listen(folder / name)
    replies = DirectReplies(folder)
    try:
        assert replies.send(name, [frame("r1", 200, b"one", ""), frame("r2", 200, b"two", "")])
        connection, _ = server.accept()
        assert replies.send(name, [frame("r3", 404, b"", "ref9")])  # the same connection
        assert _read_frames(connection, 3) == [("r1", 200, b"one", None),
                                               ("r2", 200, b"two", None),
                                               ("r3", 404, None, "ref9")]
        connection.close()
    finally:
        replies.close()
        server.close()


def test_without_a_usable_socket_the_reply_goes_through_the_stream(folder, monkeypatch):
    replies = DirectReplies(folder)
    name = socket_name("gw-2-b")
    assert not replies.send(name, [frame("r", 200, b"", "")])   # nobody listens
    assert not replies.send("../escape.sock", [frame("r", 200, b"", "")])
    assert not replies.send(".replies/../../x.sock", [frame("r", 200, b"", "")])
    assert not DirectReplies(None).send(name, [frame("r", 200, b"", "")])  # no shared folder

    server = _listen(folder / name)  # listening now, but the failure is remembered a while
    try:
        assert not replies.send(name, [frame("r", 200, b"", "")])
        monkeypatch.setattr(_direct, "RETRY_AFTER_S", 0.0)
        replies._failed.clear()
        assert replies.send(name, [frame("r", 200, b"", "")])
        connection, _ = server.accept()
        connection.close()  # the gateway went away: sending fails, the stream is used
        with pytest.raises(AssertionError):
            for _ in range(200):  # the first writes may still land in the socket buffer
                assert replies.send(name, [frame("r", 200, b"x" * 65536, "")])
        assert name not in replies._sockets
    finally:
        replies.close()
        server.close()


def test_the_payload_sweeper_leaves_a_gateways_reply_socket(folder):
    import os

    from brass._payloads import FilePayloadStore

    store = FilePayloadStore(folder)
    old = store.put(b"left behind")
    server = _listen(folder / socket_name("gw-3-c"))
    try:
        for name in (old, socket_name("gw-3-c")):
            os.utime(folder / name, (0, 0), follow_symlinks=False)
        assert store.sweep(older_than_s=60) == 1
        assert sorted(os.listdir(folder / _direct.FOLDER)) == ["gw-3-c.sock"]
    finally:
        server.close()


def test_the_sockets_of_gateways_that_are_gone_are_swept_and_only_those(folder):
    import os

    live = _listen(folder / socket_name("gw-live"))
    for name in ("gw-dead", "gw-starting"):  # bound, then closed without removing the file
        _listen(folder / socket_name(name)).close()
    (folder / _direct.FOLDER / "notes.txt").write_text("not a socket")
    try:
        for name in ("gw-live", "gw-dead"):
            os.utime(folder / socket_name(name), (0, 0), follow_symlinks=False)
        os.utime(folder / _direct.FOLDER / "notes.txt", (0, 0))
        assert _direct.sweep_sockets(folder, older_than_s=60) == 1
        assert sorted(os.listdir(folder / _direct.FOLDER)) == [
            "gw-live.sock", "gw-starting.sock", "notes.txt"]
        assert _direct.sweep_sockets(folder / "elsewhere") == 0  # no reply folder: nothing
    finally:
        live.close()
