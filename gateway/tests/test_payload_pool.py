"""Payload files kept for reuse: the store's keep / reuse (``brass._payloads``) and the
gateway's pool per service version (``brass_gateway.payload_pool``). End to end, through a
platform, in tests/test_calls.py."""

from __future__ import annotations

import os

import pytest

from brass._payloads import FilePayloadStore
from brass_gateway.payload_pool import LARGEST, PayloadPool


def kept_files(store: FilePayloadStore) -> list[str]:
    return sorted(n for n in os.listdir(store.directory) if n.startswith(".kept-"))


def test_a_payload_written_over_a_kept_file_holds_only_itself(tmp_path):
    store = FilePayloadStore(tmp_path / "payloads")
    large = store.put(b"L" * 100_000)
    name, size = store.keep(large)
    assert size == 100_000 and kept_files(store) == [name]
    ino = os.stat(store.directory / name).st_ino
    small = store.put_parts([b"small ", memoryview(b"payload")], reuse=name)
    assert store.get(small)[:] == b"small payload"  # cut to size: none of the old bytes
    assert os.stat(store.directory / small).st_ino == ino and kept_files(store) == []
    with pytest.raises(FileNotFoundError):
        store.get(large)  # the old name is gone


def test_a_kept_file_that_is_gone_means_a_new_file(tmp_path):
    store = FilePayloadStore(tmp_path / "payloads")
    name, _ = store.keep(store.put(b"first"))
    store.discard(name)
    assert not store.holds(name)
    ref = store.create(reuse=name)
    ref.write_parts([b"second"])
    assert store.get(ref.finish())[:] == b"second"
    assert store.keep("0123abcd") is None  # never stored


def test_only_kept_names_are_reused_or_discarded(tmp_path):
    store = FilePayloadStore(tmp_path / "payloads")
    ref = store.put(b"a payload under its own name")
    with pytest.raises(KeyError, match="not valid"):
        store.discard(ref)
    with pytest.raises(KeyError, match="not valid"):
        store.discard(".kept-../../etc")
    other = store.put_parts([b"new"], reuse=ref)  # not a kept name: left alone
    assert store.get(ref)[:] == b"a payload under its own name"
    assert store.get(other)[:] == b"new"


def test_the_pool_keeps_files_per_service_and_kind(tmp_path):
    store = FilePayloadStore(tmp_path / "payloads")
    pool = PayloadPool(store, files=2)
    pool.give("a/x@1.0.0", "request", store.put(b"r" * 10))
    assert pool.take("a/x@1.0.1", "request") is None  # another version: another user
    assert pool.take("a/x@1.0.0", "reply") is None
    name, size = pool.take("a/x@1.0.0", "request")  # type: ignore[misc]
    assert size == 10 and pool.take("a/x@1.0.0", "request") is None
    pool.give_kept("a/x@1.0.0", "request", name, size)  # offered, not used: back
    assert pool.take("a/x@1.0.0", "request") == (name, size)


def test_the_pool_is_bounded_and_emptied_on_close(tmp_path):
    store = FilePayloadStore(tmp_path / "payloads")
    pool = PayloadPool(store, files=2, max_bytes=250)
    for n in range(3):
        pool.give("a/x@1", "reply", store.put(bytes([n]) * 100))
    assert len(kept_files(store)) == 2  # two per kind: the oldest was deleted
    pool.give("a/y@1", "reply", store.put(b"y" * 100))
    assert len(kept_files(store)) == 2  # 300 bytes > 250: the least recent went
    taken = pool.take("a/x@1", "reply")
    assert taken is not None and pool.take("a/x@1", "reply") is None
    store.discard(taken[0])  # taken: the taker's to use or delete
    big = store.keep(store.put(b"b"))
    assert big is not None
    pool.give_kept("a/z@1", "reply", big[0], LARGEST + 1)  # too large to keep
    assert not store.holds(big[0])
    pool.close()
    assert kept_files(store) == []

