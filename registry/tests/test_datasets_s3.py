"""The S3 object store, against moto's S3 server mode (a real HTTP S3 endpoint on
127.0.0.1, the only one that runs on these machines), behind the same interface as the
filesystem store: content addressing, verified uploads and downloads, datasets whose blobs
live in the bucket, and workers that materialise them from a local download cache."""

from __future__ import annotations

import hashlib
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from brass import DatasetRef, InternalError, NotFound, ValidationError
from brass._resources import Change, ChangeKind
from brass_registry.blobs import blob_store_from_env, missing, put_bytes
from brass_registry.datasets import FilesystemDatasetStore
from brass_registry.materialize import LocalMaterializer
from conftest import stop_process, wait_for

boto3 = pytest.importorskip("boto3")
BUCKET = "brass-test-blobs"


@pytest.fixture(scope="module")
def s3_endpoint(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    log = open(tmp_path_factory.mktemp("moto") / "moto.log", "wb")  # noqa: SIM115
    server = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p",
                               str(port)], stdout=log, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"

    def up() -> bool:
        assert server.poll() is None, "moto's server exited"
        try:
            return httpx.get(f"{url}/moto-api/", timeout=2).status_code == 200
        except httpx.HTTPError:
            return False

    try:
        wait_for(up, 60, what="moto's S3 server")
        yield url
    finally:
        stop_process(server)
        log.close()


@pytest.fixture()
def s3(s3_endpoint: str, monkeypatch: pytest.MonkeyPatch, request: Any) -> Any:
    """An S3BlobStore on a fresh prefix of the test bucket, built from the environment the
    way workers and ``brass up`` build it."""
    for name, value in (("AWS_ACCESS_KEY_ID", "testing"), ("AWS_SECRET_ACCESS_KEY", "testing"),
                        ("AWS_DEFAULT_REGION", "us-east-1")):
        monkeypatch.setenv(name, value)
    client = boto3.client("s3", endpoint_url=s3_endpoint)
    if BUCKET not in [b["Name"] for b in client.list_buckets()["Buckets"]]:
        client.create_bucket(Bucket=BUCKET)
    monkeypatch.setenv("BRASS_BLOB_STORE", f"s3://{BUCKET}/{request.node.name}")
    monkeypatch.setenv("BRASS_S3_ENDPOINT_URL", s3_endpoint)
    return blob_store_from_env(Path("/nonexistent"))


def keys(store: Any) -> list[str]:
    listed = store.client.list_objects_v2(Bucket=store.bucket, Prefix=store.prefix)
    return sorted(o["Key"] for o in listed.get("Contents", []))


def test_identical_content_is_stored_once(s3, tmp_path):
    (tmp_path / "a").write_bytes(b"same bytes")
    (tmp_path / "b").write_bytes(b"same bytes")
    first, second = s3.put_file(tmp_path / "a"), s3.put_file(tmp_path / "b")
    assert first == second and first.size == 10
    assert keys(s3) == [f"{s3.prefix}blobs/{first.digest[:2]}/{first.digest}"]
    other = put_bytes(s3, b"other")
    assert s3.sizes([first.digest, other.digest, "f" * 64]) == {first.digest: 10,
                                                                 other.digest: 5}
    assert missing(s3, ["f" * 64, first.digest, "f" * 64]) == ["f" * 64]


def test_an_upload_that_does_not_match_its_name_is_refused(s3):
    writer = s3.writer()
    writer.write(b"what was sent")
    with pytest.raises(ValidationError, match="hashes to .* nothing was stored"):
        writer.commit(hashlib.sha256(b"what was meant").hexdigest())
    assert keys(s3) == []


def test_reads_are_verified_and_corruption_is_reported(s3, tmp_path):
    blob = put_bytes(s3, b"precious")
    assert s3.read(blob.digest, "f") == b"precious"
    s3.fetch(blob.digest, tmp_path / "copy", "f")
    assert (tmp_path / "copy").read_bytes() == b"precious"
    s3.client.put_object(Bucket=BUCKET, Key=s3.key(blob.digest), Body=b"tampered")
    with pytest.raises(InternalError, match="corrupt"):
        s3.read(blob.digest, "f")
    with pytest.raises(InternalError, match="corrupt"):
        s3.fetch(blob.digest, tmp_path / "again", "f")
    assert not (tmp_path / "again").exists()
    with pytest.raises(NotFound, match="missing from the object store"):
        s3.read("e" * 64, "f")


def test_datasets_with_blobs_in_s3_version_commit_and_materialise(s3, tmp_path):
    store = FilesystemDatasetStore(tmp_path / "records", s3)
    source = tmp_path / "tree"
    (source / "objects").mkdir(parents=True)
    (source / "objects" / "mug.obj").write_text("v 0 0 0\n")
    (source / "log.txt").write_text("0\n")
    first = store.push_directory(source, "lab/s3")
    (tmp_path / "extra").write_text("1\n")
    second = store.commit("lab/s3", first.version,
                          [Change(ChangeKind.APPEND, "log.txt", tmp_path / "extra")])
    assert s3.read(second.files["log.txt"].blob, "log") == b"0\n1\n"
    assert not (tmp_path / "records" / "blobs").exists()  # no blob on this disk
    materializer = LocalMaterializer(s3, tmp_path / "cache")
    latest = store.resolve(DatasetRef.parse("lab/s3"))
    root = materializer.materialize(latest)
    assert (root / "objects" / "mug.obj").read_text() == "v 0 0 0\n"
    assert (root / "log.txt").read_text() == "0\n1\n"
    downloaded = sorted(p.name for p in (tmp_path / "cache" / "blobs").rglob("*")
                        if p.is_file())
    assert downloaded == sorted(e.blob for e in latest.files.values())  # once, locally
    s3.client.put_object(Bucket=BUCKET, Key=s3.key(first.files["log.txt"].blob), Body=b"x")
    with pytest.raises(InternalError, match="corrupt"):
        LocalMaterializer(s3, tmp_path / "cache2").materialize(first)
