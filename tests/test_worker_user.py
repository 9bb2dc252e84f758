"""A platform running as root runs no service code as root: each service version's local
workers have a uid of their own, in the ``brass`` group only, and cannot open the
platform's private files."""

from __future__ import annotations

import grp
import os
import tempfile
from pathlib import Path

import pytest
from brass_test_services import Echo

from brass import Service, String, input, output
from brass_registry.worker_user import WORKER_GROUP, WorkerAccount, WorkerAccounts, reachable

as_root = pytest.mark.skipif(os.geteuid() != 0,
                             reason="workers change user only when the platform runs as root;"
                                    " this run is not root")


class FileProbe(Service):
    """Tries to open a file as its worker."""

    version = "1.0.0"

    @input(String, "path")
    @output(String, "outcome")
    def open_file(self, path: str) -> str:
        try:
            with open(path, "rb") as f:
                f.read(1)
        except PermissionError:
            return "refused"
        return "read"


def status_ids(pid: int) -> dict[str, list[int]]:
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    fields = dict(line.split(":", 1) for line in lines if ":" in line)
    return {k: [int(v) for v in fields[k].split()] for k in ("Uid", "Gid", "Groups")}


@pytest.fixture(scope="module")
def echoes(platform):
    platform.load(Echo, "uidtest/first")
    platform.load(Echo, "uidtest/second")
    return [platform.connect(f"brass://uidtest/{name}") for name in ("first", "second")]


@as_root
@pytest.mark.slow  # loads two services
def test_workers_are_not_root_and_each_version_has_its_own_uid(echoes):
    ids = [status_ids(int(echo.echo(1)[1])) for echo in echoes]
    for found in ids:
        assert 0 not in found["Uid"]  # real, effective, saved and file-system uid
        assert set(found["Gid"]) == {grp.getgrnam(WORKER_GROUP).gr_gid}
        assert found["Groups"] == []  # none of root's supplementary groups
    assert ids[0]["Uid"][0] != ids[1]["Uid"][0]


@as_root
def test_a_worker_cannot_open_the_platforms_private_files(platform):
    platform.load(FileProbe, "uidtest/probe")
    probe = platform.connect("brass://uidtest/probe")
    for private in ("token", "redis_url", "redis.db"):
        assert probe.open_file(str(platform.home / private)) == "refused"
    assert probe.open_file(str(Path(__file__))) == "read"  # a world-readable file


def test_reachability_follows_every_folder_on_the_way():
    with tempfile.TemporaryDirectory(dir="/tmp") as top:
        os.chmod(top, 0o755)
        closed = Path(top) / "closed"
        (closed / "inner").mkdir(parents=True)
        closed.chmod(0o700)
        stranger = WorkerAccount(uid=2_999_999, gid=2_999_999)
        assert not reachable(closed / "inner", stranger)
        closed.chmod(0o711)  # searchable, not listable: enough to pass through
        assert reachable(closed / "inner", stranger)
        closed.chmod(0o750)
        assert reachable(closed / "inner", WorkerAccount(uid=2_999_999, gid=os.getgid()))


@pytest.mark.parametrize(("name", "expected"), [
    ("no-such-user-here", "BRASS_WORKER_USER='no-such-user-here': no such user"),
    ("root", "BRASS_WORKER_USER='root' is root; name an unprivileged account"),
])
def test_a_bad_configured_worker_user_is_refused(name, expected):
    with pytest.raises(ValueError, match=expected):
        WorkerAccounts(redis=None, configured=name)


def test_a_configured_worker_user_runs_every_worker():
    import pwd

    nobody = pwd.getpwnam("nobody")
    accounts = WorkerAccounts(redis=None, configured="nobody")
    assert accounts.for_service("a/b@1.0.0") == accounts.for_service("c/d@2.0.0") == \
        WorkerAccount(nobody.pw_uid, nobody.pw_gid)


class NetProbe(Service):
    """Tries to open a TCP connection from its worker."""

    version = "1.0.0"

    @input(String, "address")
    @output(String, "outcome")
    def connect(self, address: str) -> str:
        import socket

        host, _, port = address.rpartition(":")
        try:
            with socket.create_connection((host, int(port)), timeout=5):
                return "connected"
        except OSError as exc:
            return f"refused: {exc}"


class NetProbeWithNetwork(NetProbe):
    """The same, for a service whose manifest asks for the network."""

    network = True


@as_root
@pytest.mark.slow  # loads two services
def test_workers_have_no_network_unless_their_manifest_asks(platform):
    import socket

    listener = socket.create_server(("127.0.0.1", 0))
    address = f"127.0.0.1:{listener.getsockname()[1]}"
    try:
        platform.load(NetProbe, "nettest/closed")
        platform.load(NetProbeWithNetwork, "nettest/open")
        closed = platform.connect("brass://nettest/closed").connect(address)
        opened = platform.connect("brass://nettest/open").connect(address)
    finally:
        listener.close()
    assert closed.startswith("refused") and "unreachable" in closed.lower(), closed
    assert opened == "connected"
