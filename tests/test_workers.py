"""Workers: competing consumers share the load, a SIGKILLed worker's call is finished by
another (once), deadlines give 504, startup runs once per read-only mapping, and methods
that change the instance fail with a statelessness error."""

from __future__ import annotations

import errno
import os
import secrets
import shutil
import signal
import tempfile
import threading
from pathlib import Path

import pytest
from brass_test_services import Echo, Recorder, Slow, StartupCounter, Stateful

import brass
from brass import _keys
from brass_registry.datasets import FilesystemDatasetStore
from conftest import wait_for


def test_two_replicas_share_the_load(platform):
    platform.load(Echo, "test/balanced", replicas=2)
    service = platform.connect("brass://test/balanced")
    pids = set()
    for _ in range(60):
        pids.add(service.echo(0)[1])
        if len(pids) == 2:
            break
    assert len(pids) == 2


def test_deadline_gives_504(platform):
    platform.load(Slow, "test/slow_deadline")
    service = platform.connect("brass://test/slow_deadline")
    with pytest.raises(brass.DeadlineExceeded, match="no reply within 0.5 s"):
        service.sleep.call(3.0, "", timeout_s=0.5)


@pytest.fixture()
def dataset(platform, tmp_path):
    def push(name: str, files: dict[str, str]) -> str:
        root = tmp_path / name.replace("/", "_")
        for rel, text in files.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_text(text)
        with platform.http() as http:
            import io
            import tarfile

            buffer = io.BytesIO()
            with tarfile.open(fileobj=buffer, mode="w") as archive:
                archive.add(root, arcname=".")
            response = http.put(f"/v1/datasets/{name}", content=buffer.getvalue())
        assert response.status_code == 200, response.text
        return f"{name}@{response.json()['version']}"
    return push


@pytest.fixture()
def worker_writable():
    """A folder workers can write to even when they run as another user (not under
    pytest's 0700 temporary folder)."""
    folder = Path(tempfile.mkdtemp(prefix="brass-test-"))
    folder.chmod(0o777)
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def _records(platform, dataset: str) -> str:
    """The text of ``records.txt`` in a version of a dataset (``ns/name@version``, or its
    head), read from the platform's dataset store."""
    store = FilesystemDatasetStore(platform.home / "datasets")
    files = store.resolve(brass.DatasetRef.parse(dataset)).files
    return Path(store.blob_path(files["records.txt"].blob)).read_text()


def _head_version(platform, dataset: str) -> int:
    store = FilesystemDatasetStore(platform.home / "datasets")
    return store.resolve(brass.DatasetRef.parse(dataset)).version


def _replies_written(platform, request_id: str) -> list[int]:
    """The status of every reply workers wrote for ``request_id`` to the gateways' reply
    streams. (A first delivery may answer on the gateway's socket instead; a redelivered
    one never does, so a call finished by another worker is answered here or not at all.)"""
    redis = platform.redis()
    return [int(fields[b"status"]) for key in redis.scan_iter(match=_keys.replies("*"))
            for _, fields in redis.xrange(key) if fields[b"id"] == request_id.encode()]


def _assert_answered_once(platform, service: str, answer) -> None:
    """``answer`` is the only reply written for its request, and nothing of the request
    is left pending for yet another worker to run."""
    assert _replies_written(platform, answer.meta["request_id"]) == [200]
    assert platform.redis().xpending(_keys.stream(service), _keys.GROUP)["pending"] == 0


def _exited(pid: int) -> bool:
    """Whether process ``pid`` has exited (gone, or a zombie its parent has not reaped):
    either way its sockets are closed."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_killed_worker_call_is_finished_by_another_once(platform, dataset, worker_writable):
    log = dataset("test/failover_log", {"README": "records"})
    platform.load(Recorder, "test/recorder", replicas=2)
    service = platform.connect("brass://test/recorder", data_mapping={"log": log})
    pid_file = worker_writable / "pid"
    result: dict[str, object] = {}

    def call() -> None:
        result["value"] = service.append.call("only-once", 1.5, str(pid_file), timeout_s=60)

    caller = threading.Thread(target=call)
    caller.start()
    first_pid = int(wait_for(lambda: pid_file.exists() and pid_file.read_text(), 30,
                             what="the call to start"))
    os.kill(first_pid, signal.SIGKILL)
    wait_for(lambda: pid_file.read_text() != str(first_pid), 30,
             what="another worker to claim the call")
    caller.join(timeout=60)
    assert not caller.is_alive()
    answer = result["value"]
    assert answer.meta["worker"] and int(pid_file.read_text()) != first_pid
    _assert_answered_once(platform, "test/recorder@1.0.0", answer)
    version = answer.meta["datasets"]["log"]
    assert _records(platform, f"test/failover_log@{version}") == "only-once\n"  # once
    # the controller replaces the killed replica
    wait_for(lambda: len(platform.live_workers("test/recorder@1.0.0")) == 2, 30,
             what="the replica to be replaced")


def _reader_waits(fifo: Path) -> int | None:
    """A write end of ``fifo`` once a reader has opened it (None while none has)."""
    try:
        return os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno != errno.ENXIO:  # ENXIO: no reader yet
            raise
        return None


def test_worker_killed_after_its_commit_is_answered_by_another_without_a_second_commit(
        platform, dataset, worker_writable):
    """The first worker's side effect, its record committed to the writable dataset, is
    done when it is killed, before it has recorded that commit or replied.

    To stop it there, the blob of the head's records.txt becomes a FIFO while the call runs:
    the worker's commit (which appends to that blob) waits reading it. Redis is then paused
    for writes and the blob's bytes are fed through the FIFO, so the commit lands and the
    worker waits on its next Redis write (recording the commit), where it is killed."""
    seed = f"seed {secrets.token_hex(8)}\n"  # a blob that no other dataset shares
    log = dataset("test/committed_log", {"records.txt": seed})
    base = int(log.split("@")[1])
    platform.load(Recorder, "test/recorder_committed", replicas=2)
    service = platform.connect("brass://test/recorder_committed", data_mapping={"log": log})
    pid_file, gate = worker_writable / "pid", worker_writable / "gate"
    store = FilesystemDatasetStore(platform.home / "datasets")
    blob = Path(store.blob_path(store.resolve(brass.DatasetRef.parse(log)).files[
        "records.txt"].blob))
    result: dict[str, object] = {}

    def call() -> None:
        result["value"] = service.append_when_opened.call("only-once", str(gate),
                                                          str(pid_file), timeout_s=90)

    caller = threading.Thread(target=call)
    caller.start()
    first_pid = int(wait_for(lambda: pid_file.exists() and pid_file.read_text(), 30,
                             what="the call to start"))  # its resources are attached
    blob_mode = blob.stat().st_mode
    blob.unlink()
    os.mkfifo(blob)
    blob.chmod(0o644)
    redis = platform.redis()
    try:
        gate.touch()
        fifo = wait_for(lambda: _reader_waits(blob), 30, what="the first worker to commit")
        redis.execute_command("CLIENT", "PAUSE", 60_000, "WRITE")  # reads go on
        try:
            os.set_blocking(fifo, True)
            os.write(fifo, seed.encode())
            os.close(fifo)
            wait_for(lambda: _head_version(platform, "test/committed_log") == base + 1, 30,
                     what="the first worker's commit to land")
            os.kill(first_pid, signal.SIGKILL)
            wait_for(lambda: _exited(first_pid), 30, what="the first worker to exit")
            redis.ping()  # by now Redis has closed the dead worker's connections: the write
            # it was waiting to make is dropped, not made when the pause ends
        finally:
            redis.execute_command("CLIENT", "UNPAUSE")
    finally:
        restored = blob.with_name(f".restore-{blob.name}")
        restored.write_text(seed)
        restored.chmod(blob_mode & 0o777)
        os.replace(restored, blob)
    caller.join(timeout=90)
    assert not caller.is_alive()
    answer = result["value"]
    assert int(pid_file.read_text()) != first_pid  # another worker ran the call again ...
    assert answer.values() == 1  # (it saw only the seed: the call's version is the base)
    _assert_answered_once(platform, "test/recorder_committed@1.0.0", answer)
    assert answer.meta["datasets"]["log"] == base + 1  # ... and found the first commit
    assert _head_version(platform, "test/committed_log") == base + 1
    assert _records(platform, "test/committed_log") == seed + "only-once\n"  # just once


def test_startup_runs_once_per_read_only_mapping(platform, dataset):
    kitchen = dataset("test/kitchen", {"objects/mug.txt": "mug", "objects/bowl.txt": "bowl"})
    tools = dataset("test/tools", {"objects/hammer.txt": "hammer"})
    platform.load(StartupCounter, "test/startup")
    a1, labels_a = platform.connect("brass://test/startup",
                                    data_mapping={"models": kitchen}).describe()
    a2, _ = platform.connect("brass://test/startup", data_mapping={"models": kitchen}).describe()
    b, labels_b = platform.connect("brass://test/startup", data_mapping={"models": tools}
                                   ).describe()
    assert a1 == a2 and a1 != b
    assert labels_a == ["bowl.txt", "mug.txt"] and labels_b == ["hammer.txt"]
    service = platform.connect("brass://test/startup", data_mapping={"models": kitchen})
    assert service.read("/objects/mug.txt") == "mug"
    with pytest.raises(brass.NotFound, match="no 'objects/cup.txt'"):
        service.read("objects/cup.txt")
    result = service.describe.call()
    assert result.meta["datasets"] == {"models": int(kitchen.split("@")[1])}


def test_mapping_errors(platform, dataset):
    platform.load(StartupCounter, "test/startup_errors")
    with pytest.raises(brass.ValidationError, match="does not declare"):
        platform.connect("brass://test/startup_errors", data_mapping={"nope": "test/x"})
    service = platform.connect("brass://test/startup_errors",
                               data_mapping={"models": "test/does_not_exist"})
    with pytest.raises(brass.NotFound, match="dataset test/does_not_exist does not exist"):
        service.describe()


def test_writable_resource_commits_on_success_only(platform, dataset):
    log = dataset("test/writable_log", {"README": "x"})
    platform.load(Recorder, "test/recorder_rw")
    service = platform.connect("brass://test/recorder_rw",
                               data_mapping={"log": log.split("@")[0]})
    first = service.append.call("a", 0.0, "")
    second = service.append.call("b", 0.0, "")
    assert (first.values(), second.values()) == (0, 1)
    assert second.meta["datasets"]["log"] == first.meta["datasets"]["log"] + 1
    with pytest.raises(brass.InternalError):
        service.fail_after_write()
    assert service.append("c", 0.0, "") == 2  # the failed call committed nothing
    with pytest.raises(brass.InternalError):
        service.checkpointed_then_fail(2)  # ... but checkpoints before a failure stay
    assert service.append("d", 0.0, "") == 5


def test_method_changing_the_instance_fails_with_statelessness_error(platform):
    platform.load(Stateful, "test/stateful")
    service = platform.connect("brass://test/stateful")
    before = service.instance()
    with pytest.raises(brass.StatelessnessError, match="set attribute 'calls'"):
        service.count()
    after = service.instance()
    assert before != after  # the tainted instance was dropped; startup ran again
