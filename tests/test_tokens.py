"""Tokens: created once and shown once, stored as digests, scoped, revocable; a token with
only the call scope cannot load services or manage tokens; tokens never reach the logs."""

from __future__ import annotations

import os
import subprocess
import sys

import httpx
import pytest
from brass_test_services import Echo

import brass
from conftest import wait_for


def _cli(platform, *args):
    env = {**os.environ, "BRASS_HOME": str(platform.home), "BRASS_URL": platform.url}
    return subprocess.run([sys.executable, "-m", "brass._cli", *args], capture_output=True,
                          text=True, env=env, timeout=120)


def test_create_list_use_and_revoke_a_token(platform):
    platform.load(Echo, "test/tokens_echo")
    made = _cli(platform, "token", "create", "robot-7", "--scope", "call")
    assert made.returncode == 0, made.stderr
    token, summary = made.stdout.splitlines()[:2]
    token_id = summary.split()[1].rstrip(":")
    listing = _cli(platform, "token", "list")
    assert token_id in listing.stdout and "robot-7" in listing.stdout
    assert token not in listing.stdout

    robot = httpx.Client(base_url=platform.url, headers={"authorization": f"Bearer {token}"})
    assert robot.post("/v1/services/test/tokens_echo/latest/echo",
                      json={"inputs": {"value": 1}}).status_code == 200
    manifest = brass.build_manifest(Echo, "test", "robot_loaded").model_dump(mode="json")
    forbidden = robot.put("/v1/services/test/robot_loaded/0.1.0",
                          json={"manifest": manifest, "replicas": 0})
    assert forbidden.status_code == 403
    assert robot.get("/v1/tokens").status_code == 403

    assert _cli(platform, "token", "revoke", token_id).returncode == 0
    wait_for(lambda: robot.post("/v1/services/test/tokens_echo/latest/echo",
                                json={"inputs": {"value": 1}}).status_code == 401, 30,
             interval_s=0.25, what="the revoked token to be refused")
    robot.close()
    logs = "".join(p.read_text(errors="replace") for p in platform.home.rglob("*.log"))
    assert token not in logs and platform.token not in logs


def test_unknown_token_id_is_404(platform):
    revoked = _cli(platform, "token", "revoke", "0000000000ff")
    assert revoked.returncode == 1 and "NotFound" in revoked.stderr


@pytest.mark.parametrize("scope", ["nonsense"])
def test_bad_scope_is_refused_by_the_cli(platform, scope):
    made = _cli(platform, "token", "create", "x", "--scope", scope)
    assert made.returncode == 2 and "invalid choice" in made.stderr


def test_only_a_namespaces_owners_load_into_it(platform):
    def token(name: str) -> httpx.Client:
        made = _cli(platform, "token", "create", name, "--scope", "call", "--scope", "load")
        assert made.returncode == 0, made.stderr
        return httpx.Client(base_url=platform.url,
                            headers={"authorization": f"Bearer {made.stdout.split()[0]}"})

    def load(client: httpx.Client, ns: str, name: str, version: str) -> int:
        manifest = brass.build_manifest(Echo, ns, name, version).model_dump(mode="json")
        return client.put(f"/v1/services/{ns}/{name}/{version}",
                          json={"manifest": manifest, "replicas": 0}).status_code

    alice, bob = token("olivia"), token("mallory")
    assert load(alice, "ownerlab", "echo", "1.0.0") == 200  # claims the unowned namespace
    assert load(alice, "ownerlab", "echo", "1.1.0") == 200
    assert load(bob, "ownerlab", "echo", "2.0.0") == 403
    assert load(bob, "brass", "pointcloud_filter", "9.0.0") == 403  # the platform's own
    assert bob.put("/v1/services/ownerlab/echo/1.0.0/replicas",
                   json={"replicas": 3}).status_code == 403
    with platform.http() as admin:
        versions = admin.get("/v1/services/ownerlab/echo").json()["versions"]
    assert [v["version"] for v in versions] == ["1.0.0", "1.1.0"]
    alice.close()
    bob.close()


def test_mappings_respect_dataset_ownership_and_privacy(platform, tmp_path):
    import io
    import tarfile

    from brass_test_services import Recorder, StartupCounter

    platform.load(Recorder, "test/mapped_writer")
    platform.load(StartupCounter, "test/mapped_reader")
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as archive:
        info = tarfile.TarInfo("objects/secret.txt")
        info.size = 6
        archive.addfile(info, io.BytesIO(b"secret"))
    made = _cli(platform, "token", "create", "carol", "--scope", "call", "--scope",
                "dataset-read", "--scope", "dataset-write")
    carol = {"authorization": f"Bearer {made.stdout.split()[0]}"}
    with platform.http() as admin:
        assert admin.put("/v1/datasets/owned/log", content=buffer.getvalue()).status_code == 200
        assert admin.put("/v1/datasets/owned/private", content=buffer.getvalue()
                         ).status_code == 200
        assert admin.patch("/v1/datasets/owned/private", json={"public": False}
                           ).status_code == 200
    with httpx.Client(base_url=platform.url, headers=carol) as http:
        writes = http.post("/v1/services/test/mapped_writer/latest/append", json={
            "inputs": {"record": "x", "delay": 0.0, "pid_file": ""},
            "data_mapping": {"log": "owned/log"}})
        reads_private = http.post("/v1/services/test/mapped_reader/latest/describe", json={
            "inputs": {}, "data_mapping": {"models": "owned/private"}})
        reads_public = http.post("/v1/services/test/mapped_reader/latest/describe", json={
            "inputs": {}, "data_mapping": {"models": "owned/log"}})
    assert writes.status_code == 403  # may read it, may not write another's namespace
    assert reads_private.status_code == 404  # invisible, not forbidden
    assert "does not exist" in reads_private.json()["error"]["message"]
    assert reads_public.status_code == 200
