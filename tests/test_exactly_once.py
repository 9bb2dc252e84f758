"""A request redelivered after its first worker committed its writable changes (and died
before answering) does not commit them again; one redelivered after its first worker made
checkpoints goes on from the last of them."""

from __future__ import annotations

from pathlib import Path

import pytest

from brass import DatasetRef, _keys
from brass._worker import Worker, WorkerConfig
from brass._worker_resources import COMMIT_STARTED
from brass_registry.datasets import open_dataset_store

SERVICE = "test/recorder@1.0.0"


def _setup(redis_server, tmp_path):
    """A dataset ``lab/log`` with an empty records.txt, a worker config, and a writable
    mapping of the dataset's first version."""
    home = tmp_path / "home"
    store = open_dataset_store(home / "datasets")
    (tmp_path / "tree").mkdir()
    (tmp_path / "tree" / "records.txt").write_text("")
    base = store.push_directory(tmp_path / "tree", "lab/log")
    config = WorkerConfig(service=SERVICE, entry="brass_test_services:Recorder",
                          redis_url=f"unix://{redis_server.socket_file}", home=home)
    mapping = {"log": {"dataset": "lab/log", "version": base.version, "writable": True}}
    return store, base, config, mapping


def _records(store) -> str:
    head = store.resolve(DatasetRef.parse("lab/log"))
    return Path(store.blob_path(head.files["records.txt"].blob)).read_text()


def test_a_redelivered_request_commits_once(redis_server, tmp_path):
    store, base, config, mapping = _setup(redis_server, tmp_path)

    def run_once(worker: Worker) -> dict[str, int]:
        _, writable = worker.resources.attach(mapping, "request-1")
        with writable["log"].open("records.txt", "a") as f:
            f.write("side effect\n")
        try:
            return worker.resources.commit(writable, "request-1")
        finally:
            writable["log"].discard()

    first = run_once(Worker(config, redis=redis_server))
    second = run_once(Worker(config, redis=redis_server))  # the one that claimed it
    assert first == second
    assert store.resolve(DatasetRef.parse("lab/log")).version == base.version + 1
    assert _records(store) == "side effect\n"


def _checkpoint_then_die(worker: Worker, mapping, rid: str) -> int:
    """The first delivery: one step written and checkpointed, then the worker is gone."""
    _, writable = worker.resources.attach(mapping, rid, resume=False)
    with writable["log"].open("records.txt", "a") as f:
        f.write("step 1\n")
    version = writable["log"].checkpoint()
    writable["log"].discard()  # the scratch files a dead worker leaves: not the test's point
    return version


def _go_on(worker: Worker, mapping, rid: str, resume: bool = True
           ) -> tuple[int, dict[str, int]]:
    """The redelivery: the steps the resource does not hold yet, then the commit; returns
    the version it was attached at and what it committed."""
    _, writable = worker.resources.attach(mapping, rid, resume)
    log = writable["log"]
    with log.open("records.txt", "r") as f:
        done = f.read().splitlines()
    for step in ("step 1", "step 2"):
        if step not in done:
            with log.open("records.txt", "a") as f:
                f.write(step + "\n")
    try:
        return log.version, worker.resources.commit(writable, rid)
    finally:
        log.discard()


def test_a_redelivered_request_goes_on_from_its_last_checkpoint(redis_server, tmp_path):
    store, base, config, mapping = _setup(redis_server, tmp_path)
    checkpoint = _checkpoint_then_die(Worker(config, redis=redis_server), mapping, "request-2")

    attached, committed = _go_on(Worker(config, redis=redis_server), mapping, "request-2")

    assert checkpoint == base.version + 1 and attached == checkpoint
    assert committed == {"log": checkpoint + 1}
    assert _records(store) == "step 1\nstep 2\n"


@pytest.mark.parametrize("record", [
    COMMIT_STARTED,  # its worker died between the checkpoint's commit and recording it
    None,  # the record expired (kept an hour) in a long call
    "started on top",  # a second checkpoint had started on top of it and never landed
])
def test_a_checkpoint_whose_record_does_not_name_it_is_found_by_its_message(
        redis_server, tmp_path, record):
    store, _, config, mapping = _setup(redis_server, tmp_path)
    checkpoint = _checkpoint_then_die(Worker(config, redis=redis_server), mapping, "request-3")
    key = _keys.checkpointed(SERVICE, "request-3", "log")
    if record is None:
        redis_server.delete(key)
    else:
        redis_server.set(key, COMMIT_STARTED + b":%d" % checkpoint
                         if record == "started on top" else record)

    attached, _ = _go_on(Worker(config, redis=redis_server), mapping, "request-3")

    assert attached == checkpoint
    assert _records(store) == "step 1\nstep 2\n"


def test_another_requests_checkpoint_is_not_gone_on_from(redis_server, tmp_path):
    _, base, config, mapping = _setup(redis_server, tmp_path)
    _checkpoint_then_die(Worker(config, redis=redis_server), mapping, "request-4")
    redis_server.set(_keys.checkpointed(SERVICE, "request-5", "log"), COMMIT_STARTED)

    attached, _ = _go_on(Worker(config, redis=redis_server), mapping, "request-5")

    assert attached == base.version  # request-4's checkpoint is not request-5's


def test_a_first_delivery_starts_from_its_mapping(redis_server, tmp_path):
    _, base, config, mapping = _setup(redis_server, tmp_path)
    _checkpoint_then_die(Worker(config, redis=redis_server), mapping, "request-7")

    attached, _ = _go_on(Worker(config, redis=redis_server), mapping, "request-7",
                         resume=False)

    assert attached == base.version  # only a call that may have run before goes on

