"""Workers: competing consumers share the load, a SIGKILLed worker's call is finished by
another (once), deadlines give 504, startup runs once per read-only mapping, and methods
that change the instance fail with a statelessness error."""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path

import pytest
from brass_test_services import Echo, Recorder, Slow, StartupCounter, Stateful

import brass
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
    version = answer.meta["datasets"]["log"]
    store_root = platform.home / "datasets"
    from brass_registry.datasets import FilesystemDatasetStore

    files = FilesystemDatasetStore(store_root).resolve(
        brass.DatasetRef.parse(f"test/failover_log@{version}")).files
    blob = FilesystemDatasetStore(store_root).blob_path(files["records.txt"].blob)
    assert Path(blob).read_text() == "only-once\n"  # the side effect happened once
    # the controller replaces the killed replica
    wait_for(lambda: len(platform.live_workers("test/recorder@1.0.0")) == 2, 30,
             what="the replica to be replaced")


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
