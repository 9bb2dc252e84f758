"""A platform whose object store is S3 (moto's S3 server mode on 127.0.0.1, the only S3
endpoint that runs on these machines): ``brass dataset push`` stores the blobs in the
bucket, a worker materialises the dataset from it, and a writable resource commits back."""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from brass_test_services import Recorder, StartupCounter

import brass
from brass._dataset_transfer import DatasetTransfer
from conftest import Platform, start_platform, stop_platform, stop_process, wait_for

boto3 = pytest.importorskip("boto3")
BUCKET = "brass-platform-blobs"
CREDENTIALS = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing",
               "AWS_DEFAULT_REGION": "us-east-1"}


@pytest.fixture(scope="module")
def s3_platform(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Platform, str]]:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    logs = tmp_path_factory.mktemp("moto")
    with open(logs / "moto.log", "wb") as log:
        moto = subprocess.Popen([sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p",
                                 str(port)], stdout=log, stderr=subprocess.STDOUT)
    endpoint = f"http://127.0.0.1:{port}"
    running = None
    try:
        wait_for(lambda: moto.poll() is None and _answers(f"{endpoint}/moto-api/"), 60,
                 what="moto's S3 server")
        boto3.client("s3", endpoint_url=endpoint, **_boto_args()).create_bucket(Bucket=BUCKET)
        running = start_platform(tmp_path_factory.mktemp("brass-s3-home"), {
            **CREDENTIALS, "BRASS_BLOB_STORE": f"s3://{BUCKET}/datasets",
            "BRASS_S3_ENDPOINT_URL": endpoint}, ("--no-bundled",))
        yield running, endpoint
    finally:
        if running is not None:
            stop_platform(running)
        stop_process(moto)


def _answers(url: str) -> bool:
    try:
        return httpx.get(url, timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def _boto_args() -> dict[str, str]:
    return {"aws_access_key_id": CREDENTIALS["AWS_ACCESS_KEY_ID"],
            "aws_secret_access_key": CREDENTIALS["AWS_SECRET_ACCESS_KEY"],
            "region_name": CREDENTIALS["AWS_DEFAULT_REGION"]}


@pytest.mark.slow
def test_datasets_live_in_s3_and_workers_read_and_write_them(s3_platform, tmp_path):
    platform, endpoint = s3_platform
    source = tmp_path / "kitchen"
    (source / "objects").mkdir(parents=True)
    (source / "objects" / "mug.txt").write_text("mug")
    (source / "objects" / "cup.txt").write_text("mug")  # same content: one blob
    (source / "records.txt").write_text("")
    transfer = DatasetTransfer(platform.client(), progress=False)
    assert transfer.push(source, "lab/kitchen").uploaded_blobs == 2
    client = boto3.client("s3", endpoint_url=endpoint, **_boto_args())
    keys = [o["Key"] for o in client.list_objects_v2(Bucket=BUCKET)["Contents"]]
    assert len(keys) == 2 and all(k.startswith("datasets/blobs/") for k in keys)
    assert not (platform.home / "datasets" / "blobs").exists()  # nothing on the local disk

    platform.load(StartupCounter, "test/s3_reader")
    reader = platform.connect("brass://test/s3_reader", data_mapping={"models": "lab/kitchen"})
    assert reader.describe()[1] == ["cup.txt", "mug.txt"]
    assert reader.read("objects/mug.txt") == "mug"

    platform.load(Recorder, "test/s3_writer")
    writer = platform.connect("brass://test/s3_writer", data_mapping={"log": "lab/kitchen"})
    assert [writer.append(f"r{i}", 0.0, "") for i in range(3)] == [0, 1, 2]
    transfer.pull("lab/kitchen", tmp_path / "pulled")
    assert Path(tmp_path / "pulled" / "records.txt").read_text() == "r0\nr1\nr2\n"
    with pytest.raises(brass.NotFound, match="no version 9"):
        transfer.pull("lab/kitchen@9", tmp_path / "nothing")
