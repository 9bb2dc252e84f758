"""Datasets through a running platform: the ``brass dataset`` verbs over the push/pull
protocol (resumable), browsing through the gateway, uploads that try to leave the dataset
root, corrupt blobs, namespace ownership, read-only resources materialised once, and
writable resources committed by concurrent workers."""

from __future__ import annotations

import hashlib
import io
import os
import tarfile
import threading
from pathlib import Path

import httpx
import pytest
from brass_test_services import Recorder, StartupCounter

import brass
from brass import Service, String, data_resource, input, output
from brass._cli import main as brass_main
from brass._dataset_transfer import DatasetTransfer
from brass._digest import content_digest
from brass_registry.dataset_access import add_owner_sync
from brass_registry.datasets import FilesystemDatasetStore
from brass_registry.identity import TokenStore

# A YCB object folder (google_16k meshes, a texture) and a BigBIRD one (images, clouds,
# masks, poses, calibration), as plain files: nothing about them is special-cased.
YCB_BIGBIRD = {
    "ycb/002_master_chef_can/google_16k/textured.obj": b"v 0 0 0\nv 0 1 0\nf 1 2 1\n",
    "ycb/002_master_chef_can/google_16k/texture_map.png": b"\x89PNG\r\n\x1a\n" + bytes(200),
    "ycb/002_master_chef_can/google_16k/nontextured.ply": b"ply\nformat ascii 1.0\nend_header\n",
    "ycb/011_banana/google_16k/textured.obj": b"v 0 0 0\nv 0 1 0\nf 1 2 1\n",  # same as can
    "bigbird/advil_liqui_gels/NP1_0.jpg": b"\xff\xd8\xff" + bytes(range(256)) * 4,
    "bigbird/advil_liqui_gels/clouds/NP1_0.pcd": b"# .PCD v0.7\nPOINTS 0\nDATA ascii\n",
    "bigbird/advil_liqui_gels/masks/NP1_0_mask.pbm": b"P4\n1 1\n\x00",
    "bigbird/advil_liqui_gels/poses/NP1_0_pose.h5": b"\x89HDF\r\n\x1a\n" + bytes(64),
    "bigbird/advil_liqui_gels/calibration.h5": b"\x89HDF\r\n\x1a\ncalib",
}


@data_resource("models", type="binary")
class ReadOnlyMisuse(Service):
    """Tries to write to a read-only resource."""

    version = "1.0.0"

    @input(String, "path")
    @output(String, "done")
    def write(self, path: str) -> str:
        with self.data_resources["models"].open(path, "w") as f:
            f.write("must not land")
        return "wrote"


def make_tree(root: Path, files: dict[str, bytes]) -> Path:
    for rel, data in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    root.mkdir(parents=True, exist_ok=True)
    return root


@pytest.fixture()
def cli(platform, capsys, monkeypatch):
    """Run ``brass ...`` in this process as the platform's admin; (exit code, stdout)."""
    monkeypatch.setenv("BRASS_TOKEN", platform.token)

    def run(*args: str) -> tuple[int, str]:
        capsys.readouterr()
        code = brass_main(["--url", platform.url, *args])
        captured = capsys.readouterr()
        return code, captured.out + captured.err
    return run


@pytest.fixture()
def token(platform):
    """A token for a new non-admin identity with the given scopes."""
    def make(name: str, scopes: tuple[str, ...] = ("call", "dataset-read", "dataset-write")
             ) -> str:
        return TokenStore(platform.redis()).create_sync(name, set(scopes))
    return make


def store(platform) -> FilesystemDatasetStore:
    return FilesystemDatasetStore(platform.home / "datasets")


def transfer(platform, token: str | None = None, mode: str = "http") -> DatasetTransfer:
    return DatasetTransfer(brass.Client(platform.url, token=token or platform.token,
                                        timeout_s=120), progress=False, transfer=mode)


@pytest.mark.parametrize("mode", ["http", "local"])
def test_push_pull_ls_versions_diff_and_tag_a_ycb_bigbird_tree(platform, cli, tmp_path,
                                                               monkeypatch, mode):
    monkeypatch.setenv("BRASS_TRANSFER", mode)
    tree = {rel: data + mode.encode() for rel, data in YCB_BIGBIRD.items()}  # new content
    source = make_tree(tmp_path / "objects", tree)
    code, out = cli("dataset", "push", str(source), f"lab/objects_{mode}", "-m", "first", "-q")
    assert code == 0, out
    assert f"lab/objects_{mode}@1: {len(tree)} files" in out and "uploaded 8 blobs" in out
    code, out = cli("dataset", "ls", f"lab/objects_{mode}", "bigbird/advil_liqui_gels/masks")
    assert "bigbird/advil_liqui_gels/masks/NP1_0_mask.pbm" in out and "textured.obj" not in out
    (source / "ycb/011_banana/google_16k/textured.obj").write_bytes(b"v 1 1 %s\n" % mode.encode())
    (source / "bigbird/advil_liqui_gels/calibration.h5").unlink()
    code, out = cli("dataset", "push", str(source), f"lab/objects_{mode}", "-m", "second",
                    "-q", "--tag", "golden")
    assert code == 0 and f"lab/objects_{mode}@2" in out
    assert "uploaded 1 blobs" in out and "7 already stored" in out  # only the new content
    code, out = cli("dataset", "versions", f"lab/objects_{mode}")
    assert out.index("@2") < out.index("@1") and "[golden]" in out and "second" in out
    code, out = cli("dataset", "diff", f"lab/objects_{mode}@1", "golden")
    assert "0 added, 1 removed, 1 changed" in out
    assert "- bigbird/advil_liqui_gels/calibration.h5" in out
    assert "~ ycb/011_banana/google_16k/textured.obj" in out
    code, out = cli("dataset", "tag", f"lab/objects_{mode}@1", "original")
    assert code == 0 and f"lab/objects_{mode}@1 is tagged 'original'" in out
    code, out = cli("dataset", "tag", f"lab/objects_{mode}@2", "original")
    assert code == 1 and "already names version 1; move it with --force" in out
    code, out = cli("dataset", "pull", f"lab/objects_{mode}@original", str(tmp_path / "copy"),
                    "-q")
    assert code == 0 and "downloaded 8 blobs" in out
    for rel, data in tree.items():
        assert (tmp_path / "copy" / rel).read_bytes() == data
    code, out = cli("dataset", "pull", f"lab/objects_{mode}@original", str(tmp_path / "copy"),
                    "-q")
    assert f"{len(tree)} files already there" in out and "downloaded 0 blobs" in out
    code, out = cli("dataset", "ls")
    assert f"lab/objects_{mode}" in out and "golden@2" in out


def test_an_interrupted_push_resumes_with_what_is_missing(platform, tmp_path, monkeypatch):
    monkeypatch.setattr("brass._dataset_transfer.BATCH_FILES", 40)
    files = {f"scan_{i:04d}.bin": content_digest(str(i).encode()).encode() * 32
             for i in range(600)}
    source = make_tree(tmp_path / "scans", files)
    client = transfer(platform)

    class Interrupted(Exception):
        pass

    def interrupt(_: int) -> None:
        raise Interrupted  # as if the user pressed ^C after the first batch landed

    with pytest.raises(Interrupted):
        client.push(source, "lab/interrupted_scans", on_batch=interrupt)
    with pytest.raises(brass.NotFound, match="lab/interrupted_scans does not exist"):
        client.client.get_json("/v1/datasets/lab/interrupted_scans/latest")  # no version yet
    digests = sorted({content_digest(d) for d in files.values()})
    left = client.missing(brass.DatasetRef.parse("lab/interrupted_scans"), digests)
    assert 0 < len(left) < len(digests)  # some batches landed before the interruption
    report = client.push(source, "lab/interrupted_scans")
    assert (report.version, report.files) == (1, 600)
    assert (report.uploaded_blobs, report.skipped_blobs) == (len(left), 600 - len(left))
    assert client.missing(brass.DatasetRef.parse("lab/interrupted_scans"), digests) == []


def test_datasets_are_browsable_through_the_gateway(platform, tmp_path):
    transfer(platform).push(make_tree(tmp_path / "objects", YCB_BIGBIRD), "lab/browse")
    base = "/v1/datasets/lab/browse"
    with platform.http() as http:
        mesh = http.get(f"{base}/latest/files/ycb/002_master_chef_can/google_16k/textured.obj")
        assert mesh.status_code == 200 and mesh.content == YCB_BIGBIRD[
            "ycb/002_master_chef_can/google_16k/textured.obj"]
        assert mesh.headers["x-brass-dataset"] == "lab/browse@1"
        top = http.get(f"{base}/1/files").json()
        assert top["entries"] == [{"name": "bigbird", "type": "folder"},
                                  {"name": "ycb", "type": "folder"}]
        folder = http.get(f"{base}/1/files/bigbird/advil_liqui_gels").json()
        assert [e["name"] for e in folder["entries"]] == [
            "NP1_0.jpg", "calibration.h5", "clouds", "masks", "poses"]
        assert http.get(f"{base}").json()["versions"][0]["files"] == len(YCB_BIGBIRD)
        missing = http.get(f"{base}/1/files/ycb/003_cracker_box")
        assert missing.status_code == 404
        assert "no file or folder 'ycb/003_cracker_box'" in missing.json()["error"]["message"]
        assert "002_master_chef_can" in missing.json()["error"]["message"]
        for path, named in ((f"{base}/9", "no version 9"),
                            (f"{base}/nightly", "no tag 'nightly'"),
                            ("/v1/datasets/lab/nothing/latest", "lab/nothing does not exist")):
            answer = http.get(path)
            assert answer.status_code == 404 and named in answer.json()["error"]["message"]


def test_uploads_that_leave_the_dataset_root_are_refused(platform, tmp_path, cli):
    blob = content_digest(b"x")
    with platform.http() as http:
        assert http.put(f"/v1/blobs/{blob}", content=b"x").status_code == 200
        for path, why in (("../escape", "leaves the dataset root"),
                          ("/etc/passwd", "is absolute"), ("a/../../b", "leaves")):
            answer = http.post("/v1/datasets/lab/escape/versions",
                               json={"files": {path: {"blob": blob, "size": 1}}})
            assert answer.status_code == 422 and why in answer.json()["error"]["message"]
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w") as archive:
            info = tarfile.TarInfo("../../evil.txt")
            info.size = 1
            archive.addfile(info, io.BytesIO(b"x"))
        answer = http.put("/v1/datasets/lab/escape", content=buffer.getvalue())
        assert answer.status_code == 422 and "leaves the dataset root" in answer.text
    source = make_tree(tmp_path / "tree", {"ok.txt": b"ok"})
    (tmp_path / "secret").write_text("private key")
    (source / "innocent").symlink_to(tmp_path / "secret")
    code, out = cli("dataset", "push", str(source), "lab/escape", "-q")
    assert code == 1 and "is a symlink that leaves" in out
    assert "lab/escape" not in store(platform).list_datasets()


@pytest.mark.parametrize("kind", ["blake3", "sha256 (blobs made before BLAKE3)"])
def test_blobs_are_checked_against_their_names(platform, kind):
    meant = b"what was meant"
    wrong = content_digest(meant) if kind == "blake3" else hashlib.sha256(meant).hexdigest()
    with platform.http() as http:
        answer = http.put(f"/v1/blobs/{wrong}", content=b"what was sent")
        assert answer.status_code == 422 and "nothing was stored" in answer.text
        answer = http.post("/v1/datasets/lab/unstored/versions",
                           json={"files": {"a.txt": {"blob": wrong, "size": 14}}})
        assert answer.status_code == 422 and "upload them first" in answer.text
        assert answer.json()["error"]["details"]["missing"] == [wrong]


@pytest.mark.parametrize("mode", ["http", "local"])
def test_a_corrupt_blob_is_reported_and_never_served(platform, tmp_path, mode):
    secret = b"the original content %s " % mode.encode() * 10
    transfer(platform, mode=mode).push(make_tree(tmp_path / "c", {"data.bin": secret}),
                                       f"lab/corrupt_{mode}")
    blob = store(platform).blob_path(content_digest(secret))
    os.chmod(blob, 0o644)
    blob.write_bytes(b"flipped bits " * 10)
    with platform.http() as http:
        answer = http.get(f"/v1/datasets/lab/corrupt_{mode}/latest/files/data.bin")
        assert answer.status_code == 500 and "is corrupt" in answer.json()["error"]["message"]
        assert b"flipped" not in answer.content
    with pytest.raises(brass.InternalError, match="corrupt"):
        transfer(platform, mode=mode).pull(f"lab/corrupt_{mode}", tmp_path / "pulled")
    assert not (tmp_path / "pulled" / "data.bin").exists()


def test_only_owners_push_others_read_public_datasets(platform, tmp_path, token):
    alice, bob = token("alice"), token("bob")
    reader = token("reader", ("call", "dataset-read"))
    source = make_tree(tmp_path / "t", {"readme.txt": b"hello"})
    transfer(platform, alice).push(source, "alicelab/shared")  # claims the namespace
    with pytest.raises(brass.Forbidden, match="namespace 'alicelab' belongs to its owners"):
        transfer(platform, bob).push(source, "alicelab/shared")
    with pytest.raises(brass.Forbidden, match="reader may not dataset-write"):
        transfer(platform, reader).push(source, "readerlab/mine")
    transfer(platform, bob).pull("alicelab/shared", tmp_path / "bob")  # public: readable
    assert (tmp_path / "bob" / "readme.txt").read_bytes() == b"hello"
    transfer(platform, alice).push(source, "alicelab/private", public=False)
    with pytest.raises(brass.NotFound, match="dataset alicelab/private does not exist"):
        transfer(platform, bob).pull("alicelab/private", tmp_path / "nope")
    with brass.Client(platform.url, token=bob) as client:
        listed = [d["dataset"] for d in client.get_json("/v1/datasets")["datasets"]]
        assert "alicelab/shared" in listed and "alicelab/private" not in listed
        with pytest.raises(brass.Forbidden):
            client.put_json("/v1/namespaces/alicelab/owners/bob", {})
    with brass.Client(platform.url, token=alice) as client:
        owners = client.put_json("/v1/namespaces/alicelab/owners/bob", {})["owners"]
    assert owners == ["alice", "bob"]
    assert transfer(platform, bob).push(source, "alicelab/shared").version == 2
    add_owner_sync(platform.redis(), "readerlab", "reader")  # owning is not enough ...
    with pytest.raises(brass.Forbidden, match="may not dataset-write"):  # ... without scope
        transfer(platform, reader).push(source, "readerlab/mine")
    with brass.Client(platform.url, token="brs_not-a-token") as client, \
            pytest.raises(brass.Unauthorized):
        client.get_json("/v1/datasets")


def _cache_tree(platform, dataset: str, version: int) -> Path:
    ns, name = dataset.split("/")
    return platform.home / "cache" / "datasets" / "trees" / ns / name / str(version)


def test_read_only_resources_are_materialised_once_and_pinned(platform, tmp_path):
    files = {"objects/mug.txt": b"mug", "objects/bowl.txt": b"bowl"}
    transfer(platform).push(make_tree(tmp_path / "v1", files), "lab/kitchen")
    platform.load(StartupCounter, "test/materialised")
    service = platform.connect("brass://test/materialised",
                               data_mapping={"models": "lab/kitchen@1"})
    assert service.read("objects/mug.txt") == "mug"
    marker = _cache_tree(platform, "lab/kitchen", 1) / ".brass-complete"
    built = marker.stat().st_ino  # a rebuild makes a new marker file
    mug = marker.parent / "files" / "objects" / "mug.txt"
    blob = store(platform).blob_path(content_digest(b"mug"))
    # a hard link, not a copy (built by the gateway when workers run as other users, who
    # may not hard-link the platform's blobs)
    assert mug.stat().st_ino == blob.stat().st_ino and mug.stat().st_mode & 0o222 == 0
    transfer(platform).push(make_tree(tmp_path / "v2", {"objects/cup.txt": b"cup"}),
                            "lab/kitchen")
    for _ in range(3):  # pinned: the new version does not leak in, and nothing is rebuilt
        result = service.describe.call()
        assert result.values()[1] == ["bowl.txt", "mug.txt"]
        assert result.meta["datasets"] == {"models": 1}
    assert marker.stat().st_ino == built
    latest = platform.connect("brass://test/materialised", data_mapping={"models": "lab/kitchen"})
    assert latest.describe.call().meta["datasets"] == {"models": 2}


def test_writing_to_a_read_only_resource_fails_and_commits_nothing(platform, tmp_path):
    transfer(platform).push(make_tree(tmp_path / "m", {"a.txt": b"a"}), "lab/readonly")
    platform.load(ReadOnlyMisuse, "test/read_only_misuse")
    service = platform.connect("brass://test/read_only_misuse",
                               data_mapping={"models": "lab/readonly"})
    with pytest.raises(brass.Forbidden, match="'models' .*is read-only; declare it with"):
        service.write("a.txt")
    assert store(platform).versions("lab/readonly") == [1]


def test_a_mapping_naming_an_undeclared_resource_is_422(platform):
    platform.load(StartupCounter, "test/undeclared")
    with platform.http() as http:
        answer = http.post("/v1/services/test/undeclared/latest/describe",
                           json={"inputs": {}, "data_mapping": {"modles": "lab/kitchen"}})
    assert answer.status_code == 422
    assert "resource(s) ['modles'] that test/undeclared does not declare" in answer.text


def _records(platform, dataset: str) -> list[str]:
    found = store(platform).resolve(brass.DatasetRef.parse(dataset))
    return store(platform).blob_path(found.files["records.txt"].blob).read_text().splitlines()


def test_concurrent_writers_through_workers_lose_nothing(platform, tmp_path):
    transfer(platform).push(make_tree(tmp_path / "log", {"README": b"log"}), "lab/shared_log")
    platform.load(Recorder, "test/recorders", replicas=3)
    errors: list[BaseException] = []

    def robot(n: int) -> None:
        service = platform.connect("brass://test/recorders",
                                   data_mapping={"log": "lab/shared_log"})
        try:
            for i in range(15):
                service.append(f"robot {n} record {i}", 0.02, "")
        except BaseException as exc:  # reported below, in the test's thread
            errors.append(exc)

    threads = [threading.Thread(target=robot, args=(n,)) for n in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=240)
    assert not errors and not any(t.is_alive() for t in threads)
    records = _records(platform, "lab/shared_log")
    assert sorted(records) == sorted(f"robot {n} record {i}" for n in range(4)
                                     for i in range(15))
    assert store(platform).versions("lab/shared_log") == list(range(1, 62))


def test_conflicting_whole_file_writes_are_409_and_commit_nothing(platform, tmp_path):
    transfer(platform).push(make_tree(tmp_path / "s", {"summary.txt": b"v1"}), "lab/summary")
    platform.load(Recorder, "test/overwriter")
    stale = platform.connect("brass://test/overwriter", data_mapping={"log": "lab/summary@1"})
    assert stale.overwrite("first") == 5  # based on @1, commits @2
    with pytest.raises(brass.Conflict, match="'summary.txt' was changed by another writer"):
        stale.overwrite("second")  # also based on @1: @2 changed the file since
    assert store(platform).versions("lab/summary") == [1, 2]
    summary = store(platform).resolve(brass.DatasetRef.parse("lab/summary")).files
    assert store(platform).blob_path(summary["summary.txt"].blob).read_text() == "first"


def test_dataset_help_lists_every_verb(capsys):
    with pytest.raises(SystemExit) as done:
        brass_main(["dataset", "--help"])
    out = capsys.readouterr().out
    assert done.value.code == 0
    assert "{push,pull,ls,versions,diff,tag}" in out


def test_large_files_stream_one_by_one_both_ways(platform, tmp_path):
    """Files over 16 MB go as single streamed blobs (PUT /v1/blobs/{digest}, GET .../files),
    whatever characters their names hold."""
    big = hashlib.sha256(b"seed").digest() * (17 * 1024 * 1024 // 32 + 1)
    name = "scans/scan #1 (raw)?.bin"
    source = make_tree(tmp_path / "big", {name: big, "small.txt": b"small"})
    report = transfer(platform).push(source, "lab/large")
    assert (report.uploaded_blobs, report.uploaded_bytes) == (2, len(big) + 5)
    pulled = transfer(platform).pull("lab/large", tmp_path / "copy")
    assert pulled.downloaded_blobs == 2
    assert (tmp_path / "copy" / name).read_bytes() == big
    assert not list((tmp_path / "copy" / "scans").glob(".*"))  # no temporary file left


def _append_with_id(platform, request_id: str, record: str):
    body = {"inputs": {"record": record, "delay": 0.0, "pid_file": ""},
            "data_mapping": {"log": "lab/retried_log"}}
    with platform.http() as http:
        return http.post("/v1/services/test/retried/latest/append", json=body,
                         headers={"x-request-id": request_id})


def test_a_call_sent_again_with_its_id_gets_the_first_reply_and_writes_once(platform,
                                                                            tmp_path):
    """Request ids make retries idempotent (DESIGN.md): a client that did not see its reply
    sends the call again with the same X-Request-Id; the worker finds the call answered and
    replies with the answer its done marker kept, without running the method again."""
    transfer(platform).push(make_tree(tmp_path / "log", {"README": b"log"}), "lab/retried_log")
    platform.load(Recorder, "test/retried")
    first = _append_with_id(platform, "retry-0123456789ab", "once")
    again = _append_with_id(platform, "retry-0123456789ab", "once")
    assert first.status_code == again.status_code == 200, again.text
    assert again.json() == first.json()  # meta too: the worker and the method's duration
    assert _records(platform, "lab/retried_log") == ["once"]
    other = _append_with_id(platform, "retry-ba9876543210", "twice")
    assert other.status_code == 200 and other.json()["outputs"]["lines_seen"] == 1
    assert _records(platform, "lab/retried_log") == ["once", "twice"]
    # another caller's call with the same id gets neither the answer nor a second run
    token = TokenStore(platform.redis()).create_sync("retry-other", {"call", "dataset-read",
                                                                      "dataset-write"})
    add_owner_sync(platform.redis(), "lab", "retry-other")
    with httpx.Client(base_url=platform.url, timeout=60,
                      headers={"authorization": f"Bearer {token}"}) as http:
        stolen = http.post("/v1/services/test/retried/latest/append", headers={
            "x-request-id": "retry-0123456789ab"}, json={
            "inputs": {"record": "theirs", "delay": 0.0, "pid_file": ""},
            "data_mapping": {"log": "lab/retried_log"}})
    assert stolen.status_code == 409, stolen.text
    assert "another caller" in stolen.json()["error"]["message"]
    assert "once" not in stolen.text
    assert _records(platform, "lab/retried_log") == ["once", "twice"]

