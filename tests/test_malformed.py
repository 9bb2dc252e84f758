"""A corpus of malformed bodies through both encodings: each gets its own status (400, 413
or 422), never a 5xx, and the gateway's memory comes back to where it was."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import msgpack
import pytest
from brass_test_services import Echo

BINARY = "application/x-brass-msgpack"


def ext_array(dtype: object, shape: object, index: int = 0) -> msgpack.ExtType:
    return msgpack.ExtType(1, msgpack.packb([dtype, shape, index]))


def binary(tree: object, tail: bytes = b"") -> bytes:
    return msgpack.packb(tree, use_bin_type=True) + tail


def cloud_with(array: object, tail: bytes) -> bytes:
    return binary({"inputs": {"point_cloud": {"xyz": array}, "note": ""}}, tail)


def deep(n: int) -> bytes:
    return b"\x91" * n + b"\xc0"


CORPUS = [
    ("malformed msgpack", BINARY, b"\xc1", 400),
    ("truncated msgpack", BINARY, binary({"inputs": {"note": "x" * 100}})[:20], 400),
    ("deep nesting, msgpack", BINARY, deep(100_000), 400),
    ("huge declared bin length", BINARY, binary({"inputs": {"note": ""}})[:-1]
     + b"\xc6\xff\xff\xff\xf0", 400),
    ("huge declared map length", BINARY, b"\xdf\xff\xff\xff\xff", 400),
    ("unknown ext type", BINARY, binary({"inputs": msgpack.ExtType(9, b"x")}), 400),
    ("array dtype object", BINARY, cloud_with(ext_array("object", [1, 3]),
                                               b"\xc6" + struct.pack(">I", 24) + b"\0" * 24), 422),
    ("array dtype complex", BINARY, cloud_with(ext_array("complex128", [1, 3]),
                                                b"\xc6" + struct.pack(">I", 48) + b"\0" * 48), 422),
    ("shape product != bytes", BINARY, cloud_with(ext_array("float32", [10, 3]),
                                                   b"\xc6" + struct.pack(">I", 12) + b"\0" * 12),
     422),
    ("negative shape", BINARY, cloud_with(ext_array("float32", [-1, 3]),
                                          b"\xc6" + struct.pack(">I", 12) + b"\0" * 12), 422),
    ("array data missing", BINARY, cloud_with(ext_array("float32", [1, 3]), b""), 400),
    ("huge shape", BINARY, cloud_with(ext_array("float32", [2**40, 3]),
                                      b"\xc6" + struct.pack(">I", 12) + b"\0" * 12), 422),
    ("wrong array rank", BINARY, cloud_with(ext_array("float32", [12]),
                                            b"\xc6" + struct.pack(">I", 48) + b"\0" * 48), 422),
    ("malformed JSON", "application/json", b'{"inputs": ', 400),
    ("deep nesting, JSON", "application/json", b"[" * 100_000 + b"]" * 100_000, 400),
    ("bad base64", "application/json", json.dumps({"inputs": {"point_cloud": {"xyz": {
        "dtype": "float32", "shape": [1, 3], "data": "!!!"}}, "note": ""}}).encode(), 400),
    ("JSON shape != bytes", "application/json", json.dumps({"inputs": {"point_cloud": {"xyz": {
        "dtype": "float32", "shape": [5, 3], "data": "AAAA"}}, "note": ""}}).encode(), 422),
    ("JSON dtype unknown", "application/json", json.dumps({"inputs": {"point_cloud": {"xyz": {
        "dtype": "float128", "shape": [1, 3], "data": "AAAA"}}, "note": ""}}).encode(), 422),
    ("ragged lists", "application/json", json.dumps({"inputs": {"point_cloud": {
        "xyz": [[0, 0, 1], [1]]}, "note": ""}}).encode(), 422),
    ("not an object", "application/json", b"[1, 2, 3]", 400),
    ("inputs not an object", "application/json", b'{"inputs": 5}', 422),
    ("body over the limit", "application/json", b"[" + b"0," * (17 * 1024 * 1024) + b"0]", 413),
]


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


@pytest.fixture(scope="module")
def target(platform):
    platform.load(Echo, "test/malformed")
    return platform


@pytest.mark.parametrize("name, content_type, body, status", CORPUS,
                         ids=[c[0] for c in CORPUS])
def test_each_malformed_body_gets_its_own_status(target, name, content_type, body, status):
    with target.http() as http:
        response = http.post("/v1/services/test/malformed/latest/echo_cloud", content=body,
                             headers={"content-type": content_type})
    assert response.status_code == status, (name, response.text[:300])
    assert response.json()["error"]["message"]


def test_corpus_leaves_no_5xx_no_crash_and_memory_back(target):
    with target.http() as http:
        def run_corpus() -> list[int]:
            return [http.post("/v1/services/test/malformed/latest/echo_cloud", content=body,
                              headers={"content-type": ctype}).status_code
                    for _, ctype, body, _ in CORPUS]

        run_corpus()  # warm: first-use allocations are not a leak
        before = rss_kib(target.process.pid)
        for _ in range(5):
            statuses = run_corpus()
            assert all(s < 500 for s in statuses), statuses
        after = rss_kib(target.process.pid)
        assert http.get("/readyz").status_code == 200
    assert after - before < 64 * 1024, f"gateway RSS grew {after - before} KiB"
    assert target.process.poll() is None
