"""Same-host push and pull through the gateway's transfer socket (``brass._local_transfer``,
``brass_registry.local_transfer``): what a ticket allows, what the socket refuses, and the
fall-back to HTTP when the gateway is not on this machine. The push and pull themselves,
in both modes, are in test_datasets_platform.py."""

from __future__ import annotations

import os
import socket
import stat
import subprocess
from pathlib import Path
from typing import Any

import msgpack
import pytest
from test_datasets_platform import make_tree, transfer

import brass
from brass._digest import content_digest
from brass._local_transfer import (
    MAX_FDS,
    LocalTransfer,
    TransferUnavailable,
    _Channel,
    _memory_file,
    close_all,
    receive,
    send,
)
from brass_registry.identity import TokenStore
from brass_registry.local_transfer import Grant, TransferServer


def ticket(platform: Any, dataset: str, body: dict[str, Any],
           token: str | None = None) -> Any:
    with platform.http() as http:
        if token is not None:
            http.headers["authorization"] = f"Bearer {token}"
        return http.post(f"/v1/datasets/{dataset}/local", json=body)


def channel(platform: Any, dataset: str, body: dict[str, Any]) -> _Channel:
    answer = ticket(platform, dataset, body)
    assert answer.status_code == 200, answer.text
    return _Channel(answer.json()["socket"], answer.json()["ticket"], 30)


def test_a_push_over_the_socket_stores_what_the_client_opened(platform, tmp_path):
    source = make_tree(tmp_path / "tree", {"a.txt": b"alpha", "sub/b.bin": b"beta" * 1000,
                                           "sub/same.txt": b"alpha"})
    report = transfer(platform, mode="local").push(source, "lab/local_push")
    assert (report.files, report.uploaded_blobs, report.skipped_blobs) == (3, 2, 0)
    again = transfer(platform, mode="local").push(source, "lab/local_push")
    assert (again.version, again.uploaded_blobs, again.skipped_blobs) == (2, 0, 2)
    with platform.http() as http:
        files = http.get("/v1/datasets/lab/local_push/latest").json()["files"]
    assert files["sub/b.bin"] == {"blob": content_digest(b"beta" * 1000), "size": 4000}
    pulled = transfer(platform, mode="local").pull("lab/local_push", tmp_path / "copy")
    assert (pulled.downloaded_blobs, pulled.skipped_files) == (2, 0)
    for rel in ("a.txt", "sub/b.bin", "sub/same.txt"):
        assert (tmp_path / "copy" / rel).read_bytes() == (source / rel).read_bytes()


def test_the_socket_belongs_to_the_platform_user_alone(platform):
    answer = ticket(platform, "lab/socket_mode", {"mode": "push"})
    mode = os.stat(answer.json()["socket"]).st_mode
    assert stat.S_ISSOCK(mode) and stat.S_IMODE(mode) == 0o600


def test_a_ticket_allows_only_its_own_operation_and_version(platform, tmp_path):
    transfer(platform).push(make_tree(tmp_path / "v", {"x.txt": b"version one"}), "lab/scoped")
    outside = content_digest(b"not a file of lab/scoped")
    push = channel(platform, "lab/scoped", {"mode": "push"})
    target = tmp_path / "out.bin"
    fd = os.open(target, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        with pytest.raises(brass.ValidationError, match="'get' with a push ticket"):
            push.request({"op": "get", "blobs": [content_digest(b"version one")]}, [fd])
        pull = channel(platform, "lab/scoped", {"mode": "pull", "version": 1})
        with pytest.raises(brass.NotFound, match=r"not files of lab/scoped@1"):
            pull.request({"op": "get", "blobs": [outside]}, [fd])
        with pytest.raises(brass.ValidationError, match="'put' with a pull ticket"):
            pull.request({"op": "put"}, [fd])
        with pytest.raises(brass.ValidationError, match="1 blob\\(s\\) for 0 file"):
            pull.request({"op": "get", "blobs": [content_digest(b"version one")]}, [])
        assert pull.request({"op": "get", "blobs": [content_digest(b"version one")]},
                            [fd]) == {"sizes": [11]}
        assert target.read_bytes() == b"version one"
    finally:
        os.close(fd)
        push.close()


def commit(channel: _Channel, description: bytes) -> dict[str, Any]:
    fd = _memory_file(description)
    try:
        return channel.request({"op": "commit"}, [fd])
    finally:
        os.close(fd)


BLOB = content_digest(b"alpha")


@pytest.mark.parametrize("version, expected", [
    (b"\xc1", "not msgpack"),
    ({"files": [["a.txt", "b3-x", 1]]}, "expected a map with 'files'"),
    ({"files": {"a.txt": ["b3-x"]}}, r"file 'a.txt': expected \[blob digest, size >= 0\]"),
    ({"files": {"a.txt": [BLOB, -1]}}, r"file 'a.txt': expected \[blob digest, size >= 0\]"),
    ({"files": {"a.txt": [content_digest(b"never stored"), 12]}}, "not in the object store"),
    ({"files": {"a.txt": [BLOB, 99]}}, "differ from their blobs'"),
    ({"files": {"../a.txt": [BLOB, 5]}}, r"\.\."),
    ({"files": {"a.txt": [BLOB, 5]}, "message": "m" * 10_001}, "at most 10000 characters"),
    ({"files": {"a.txt": [BLOB, 5]}, "public": "yes"}, "'public' must be true, false"),
])
def test_a_commit_over_the_socket_is_checked_and_makes_nothing_when_wrong(
        platform, tmp_path, version, expected):
    (tmp_path / "a.txt").write_bytes(b"alpha")
    dataset = f"lab/commit_{content_digest(repr(version).encode())[-8:]}"  # one per case
    push = channel(platform, dataset, {"mode": "push"})
    try:
        assert push.request({"op": "put"}, [os.open(tmp_path / "a.txt", os.O_RDONLY)])
        raw = version if isinstance(version, bytes) else msgpack.packb(version)
        with pytest.raises(brass.ValidationError, match=expected):
            commit(push, raw)
        with platform.http() as http:
            assert http.get(f"/v1/datasets/{dataset}").status_code == 404  # no version
        made = commit(push, msgpack.packb({"files": {"a.txt": [BLOB, 5]}, "message": "ok"}))
        assert (made["dataset"], made["version"], made["files"]) == (dataset, 1, 1)
    finally:
        push.close()


def test_a_commit_takes_one_descriptor_and_a_push_ticket(platform, tmp_path):
    transfer(platform).push(make_tree(tmp_path / "v", {"x.txt": b"one"}), "lab/commit_rules")
    description = msgpack.packb({"files": {"x.txt": [content_digest(b"one"), 3]}})
    push = channel(platform, "lab/commit_rules", {"mode": "push"})
    pull = channel(platform, "lab/commit_rules", {"mode": "pull"})
    try:
        with pytest.raises(brass.ValidationError, match="with 0 file descriptor"):
            push.request({"op": "commit"}, [])
        with pytest.raises(brass.ValidationError, match="'commit' with a pull ticket"):
            commit(pull, description)
        made = commit(push, description)
        with platform.http() as http:
            first, second = (http.get(f"/v1/datasets/lab/commit_rules/{v}").json()
                             for v in (1, 2))
        assert made["version"] == 2 and second["author"] == first["author"]  # the ticket's
    finally:
        push.close()
        pull.close()


def test_unknown_tickets_are_refused(platform):
    answer = ticket(platform, "lab/any", {"mode": "push"})
    with pytest.raises(brass.Unauthorized, match="unknown or expired ticket"):
        _Channel(answer.json()["socket"], "not-a-ticket", 30)


def test_only_regular_files_are_taken(platform):
    push = channel(platform, "lab/pipes", {"mode": "push"})
    read, write = os.pipe()
    try:
        with pytest.raises(brass.ValidationError, match="not a regular file"):
            push.request({"op": "put"}, [read])
    finally:
        close_all([read, write])
        push.close()


def test_too_many_descriptors_in_one_message_are_refused(platform, tmp_path):
    push = channel(platform, "lab/many", {"mode": "push"})
    (tmp_path / "f").write_bytes(b"x")
    fds = [os.open(tmp_path / "f", os.O_RDONLY) for _ in range(MAX_FDS + 1)]
    try:
        with pytest.raises(brass.ValidationError, match=f"more than {MAX_FDS} file desc"):
            push.request({"op": "put"}, fds)
        assert push.request({"op": "put"}, fds[:1])["blobs"][0][1] == 1  # still usable
    finally:
        close_all(fds)
        push.close()


def test_tickets_follow_the_dataset_access_rules(platform, tmp_path):
    tokens = TokenStore(platform.redis())
    owner = tokens.create_sync("ticket_owner", {"call", "dataset-read", "dataset-write"})
    other = tokens.create_sync("ticket_other", {"call", "dataset-read", "dataset-write"})
    assert ticket(platform, "ticketns/data", {"mode": "push"}, owner).status_code == 200
    transfer(platform, token=owner, mode="local").push(
        make_tree(tmp_path / "p", {"secret.txt": b"s"}), "ticketns/data", public=False)
    refused = ticket(platform, "ticketns/data", {"mode": "push"}, other)
    assert refused.status_code == 403
    hidden = ticket(platform, "ticketns/data", {"mode": "pull"}, other)
    assert hidden.status_code == 404 and "ticketns/data" in hidden.text
    assert ticket(platform, "ticketns/data", {"mode": "pull"}, owner).status_code == 200
    bad = ticket(platform, "ticketns/data", {"mode": "steal"}, owner)
    assert bad.status_code == 422


def answering(path: str) -> Any:
    """A gateway elsewhere answering the ticket request with a socket at ``path``; only
    the HTTP answer is made up here."""
    return lambda method, url, body: {"socket": path, "ticket": "t"}


ELSEWHERE = "http://gateway.elsewhere:8000"


def test_a_gateway_on_another_machine_means_http(tmp_path):
    away = answering(str(tmp_path / "no-such.sock"))
    assert LocalTransfer.offer(away, ELSEWHERE, 5, "lab", "x", "push") is None
    with pytest.raises(TransferUnavailable, match="use --transfer http"):
        LocalTransfer.offer(away, ELSEWHERE, 5, "lab", "x", "push", required=True)


def test_another_gateways_socket_means_http(platform, tmp_path):
    """A socket at the advertised path that belongs to another gateway does not know the
    ticket: the client goes on over HTTP."""
    other = ticket(platform, "lab/other", {"mode": "push"}).json()["socket"]
    assert LocalTransfer.offer(answering(other), ELSEWHERE, 5, "lab", "x", "push") is None


def test_the_transfer_process_and_its_socket_end_with_the_server(tmp_path):
    server = TransferServer(tmp_path / "transfer", tmp_path / "datasets")
    made = server.grant(Grant("someone", "push", "lab/x", blob_limit=1 << 20))
    process = server._process
    assert process is not None and Path(made["socket"]).exists()
    (tmp_path / "f.txt").write_bytes(b"content")
    local = LocalTransfer(made["socket"], made["ticket"], 30)
    assert local.put([tmp_path / "f.txt"]) == [(content_digest(b"content"), 7, True)]
    local.close()
    server.close()
    assert process.poll() is not None and not Path(made["socket"]).exists()
    with pytest.raises(brass.NotFound, match="shutting down"):
        server.grant(Grant("someone", "push", "lab/x"))
    ps = subprocess.run(["pgrep", "-f", f"control-fd.*{tmp_path}"], capture_output=True)
    assert ps.returncode == 1  # no transfer process is left


def test_messages_that_are_not_maps_are_refused():
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    with ours, theirs:
        ours.send(b"\xc1")  # never valid msgpack
        with pytest.raises(brass.ValidationError, match="not msgpack"):
            receive(theirs)
        send(ours, [1, 2])  # type: ignore[arg-type]
        with pytest.raises(brass.ValidationError, match="not a map"):
            receive(theirs)
        ours.close()
        assert receive(theirs) == (None, [])
