"""A request redelivered after its first worker committed its writable changes (and died
before answering) does not commit them again."""

from __future__ import annotations

from pathlib import Path

from brass import DatasetRef
from brass._worker import Worker, WorkerConfig
from brass_registry.datasets import open_dataset_store


def test_a_redelivered_request_commits_once(redis_server, tmp_path):
    home = tmp_path / "home"
    store = open_dataset_store(home / "datasets")
    (tmp_path / "tree").mkdir()
    (tmp_path / "tree" / "records.txt").write_text("")
    base = store.push_directory(tmp_path / "tree", "lab/log")
    config = WorkerConfig(service="test/recorder@1.0.0", entry="brass_test_services:Recorder",
                          redis_url=f"unix://{redis_server.socket_file}", home=home)
    mapping = {"log": {"dataset": "lab/log", "version": base.version, "writable": True}}

    def run_once(worker: Worker) -> dict[str, int]:
        _, writable = worker.resources.attach(mapping)
        with writable["log"].open("records.txt", "a") as f:
            f.write("side effect\n")
        return worker.resources.commit(writable, "request-1")

    first = run_once(Worker(config, redis=redis_server))
    second = run_once(Worker(config, redis=redis_server))  # the one that claimed it
    assert first == second
    head = store.resolve(DatasetRef.parse("lab/log"))
    assert head.version == base.version + 1
    blob = Path(store.blob_path(head.files["records.txt"].blob))
    assert blob.read_text() == "side effect\n"
