"""Private services and datasets are invisible to other tenants: every probe answers exactly
as it would for a name that was never loaded (404, same body), never 403."""

from __future__ import annotations

import io
import tarfile

import httpx
import pytest
from brass_test_services import Echo, Recorder, StartupCounter

import brass
from brass import Json, Pipeline, Service, String, input, output
from brass._dataset_transfer import DatasetTransfer
from brass_registry.dataset_access import add_owner_sync
from brass_registry.identity import TokenStore

OWNER = "privlab"
SECRET = f"{OWNER}/secret_echo"
NEVER = f"{OWNER}/never_loaded"
ALL_SCOPES = {"call", "load", "dataset-read", "dataset-write"}


class Forwarder(Service):
    """Calls another service's echo for whoever called it (self.call)."""

    version = "1.0.0"

    @input(String, "service")
    @output(Json, "value")
    def forward(self, service: str) -> object:
        return self.call(service, "echo", "hi")[0]


@pytest.fixture(scope="module")
def tenants(platform):
    """The owner of ``privlab`` (alice), a tenant of another namespace (mallory), and the
    private service and dataset alice keeps there."""
    tokens = TokenStore(platform.redis())
    alice = tokens.create_sync("priv-alice", ALL_SCOPES)
    mallory = tokens.create_sync("priv-mallory", ALL_SCOPES)
    add_owner_sync(platform.redis(), OWNER, "priv-alice")
    add_owner_sync(platform.redis(), "probelab", "priv-mallory")
    manifest = brass.build_manifest(Echo, OWNER, "secret_echo", "1.0.0")
    with client(platform, alice) as http:
        loaded = http.put(f"/v1/services/{SECRET}/1.0.0", json={
            "manifest": manifest.model_dump(mode="json"), "replicas": 1, "public": False})
        assert loaded.status_code == 200, loaded.text
        assert http.put(f"/v1/datasets/{OWNER}/secret_data", content=_tar()
                        ).status_code == 200
        assert http.patch(f"/v1/datasets/{OWNER}/secret_data",
                          json={"public": False}).status_code == 200
    from conftest import wait_for  # not at the top: workers import this module

    wait_for(lambda: platform.live_workers(f"{SECRET}@1.0.0"), 60, what="the private worker")
    platform.load(StartupCounter, "probelab/reader")
    platform.load(Recorder, "probelab/writer")
    platform.load(Forwarder, "probelab/forwarder")
    return alice, mallory


def client(platform, token: str) -> httpx.Client:
    return httpx.Client(base_url=platform.url, timeout=60,
                        headers={"authorization": f"Bearer {token}"})


def _tar() -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as archive:
        info = tarfile.TarInfo("objects/secret.txt")
        info.size = 6
        archive.addfile(info, io.BytesIO(b"secret"))
    return buffer.getvalue()


def same_as_unknown(hidden: httpx.Response, unknown: httpx.Response, hidden_name: str,
                    unknown_name: str) -> None:
    """``hidden`` is the answer ``unknown`` is, with one name for the other."""
    assert hidden.status_code == unknown.status_code == 404
    assert hidden.text.replace(hidden_name, unknown_name) == unknown.text
    assert hidden.text.count(hidden_name) == unknown.text.count(unknown_name)


PROBES = [
    ("GET", "/v1/services/{}", None),
    ("GET", "/v1/services/{}/latest", None),
    ("GET", "/v1/services/{}/1.0.0", None),
    ("GET", "/v1/services/{}/1", None),
    ("POST", "/v1/services/{}/latest/echo", {"inputs": {"value": 1}}),
    ("POST", "/v1/services/{}/1.0.0/echo?mode=job", {"inputs": {"value": 1}}),
    ("POST", "/v1/services/{}/1.0/no_such_method", {"inputs": {}}),
]


@pytest.mark.slow  # the first one loads the tenants' services
@pytest.mark.parametrize(("verb", "path", "body"), PROBES)
def test_a_private_service_answers_others_like_an_unknown_one(platform, tenants, verb, path,
                                                              body):
    _, mallory = tenants
    with client(platform, mallory) as http:
        hidden = http.request(verb, path.format(SECRET), json=body)
        unknown = http.request(verb, path.format(NEVER), json=body)
    assert hidden.status_code == 404, hidden.text
    same_as_unknown(hidden, unknown, SECRET, NEVER)


def test_the_owner_and_admins_see_and_call_it(platform, tenants):
    alice, _ = tenants
    for token in (alice, platform.token):
        with client(platform, token) as http:
            listed = [s["service"] for s in http.get("/v1/services").json()["services"]]
            called = http.post(f"/v1/services/{SECRET}/latest/echo",
                               json={"inputs": {"value": [1, 2]}})
            assert SECRET in listed
            assert http.get(f"/v1/services/{SECRET}/1.0.0").status_code == 200
            assert called.status_code == 200 and called.json()["outputs"]["value"] == [1, 2]
            assert f"{SECRET}@1.0.0" in http.get("/v1/workers").json()["workers"]


def test_listings_leave_it_out(platform, tenants):
    _, mallory = tenants
    with client(platform, mallory) as http:
        listed = [s["service"] for s in http.get("/v1/services").json()["services"]]
        workers = http.get("/v1/workers").json()["workers"]
        desired = http.get("/v1/replicas").json()["desired"]
        unknown = http.post(f"/v1/services/{NEVER}/latest/echo", json={"inputs": {}}).json()
    assert "brass/pointcloud_filter" in listed and SECRET not in listed
    assert "brass/pointcloud_filter@1.0.0" in workers and f"{SECRET}@1.0.0" not in workers
    assert f"{SECRET}@1.0.0" not in desired
    assert SECRET not in unknown["error"]["details"]["services"]


def test_others_can_neither_change_nor_load_into_it(platform, tenants):
    _, mallory = tenants
    with client(platform, mallory) as http:
        hidden = http.patch(f"/v1/services/{SECRET}", json={"public": True})
        unknown = http.patch(f"/v1/services/{NEVER}", json={"public": True})
        replicas = http.put(f"/v1/services/{SECRET}/1.0.0/replicas", json={"replicas": 3})
    assert hidden.status_code == unknown.status_code == replicas.status_code == 403
    assert hidden.text.replace(SECRET, NEVER) == unknown.text


def test_a_pipeline_step_naming_it_is_an_unknown_service(platform, tenants):
    alice, mallory = tenants

    def pipeline(name: str, step_service: str) -> brass.PipelineSpec:
        p = Pipeline(name, "1.0.0")
        value = p.input("value", Json)
        echoed = p.step("echo", step_service, "echo", value=value)
        p.output("value", echoed["value"])
        return p.spec()

    with brass.Client(platform.url, token=mallory) as as_mallory:
        with pytest.raises(brass.NotFound) as hidden:
            as_mallory.load_pipeline(pipeline("probelab/steal", SECRET))
        with pytest.raises(brass.NotFound) as unknown:
            as_mallory.load_pipeline(pipeline("probelab/steal", NEVER))
    assert hidden.value.message.replace(SECRET, NEVER) == unknown.value.message
    # alice's public pipeline runs for her; for others its private step does not exist
    with brass.Client(platform.url, token=alice) as as_alice:
        as_alice.load_pipeline(pipeline(f"{OWNER}/public_pipe", SECRET))
    with client(platform, alice) as http:
        ran = http.post(f"/v1/services/{OWNER}/public_pipe/latest/run",
                        json={"inputs": {"value": "hi"}})
    assert ran.status_code == 200 and ran.json()["outputs"]["value"] == "hi"
    with client(platform, mallory) as http:
        refused = http.post(f"/v1/services/{OWNER}/public_pipe/latest/run",
                            json={"inputs": {"value": "hi"}})
        unknown_step = http.post(f"/v1/services/{NEVER}/latest/run", json={"inputs": {}})
    assert refused.status_code == 404
    assert refused.json()["error"]["message"].replace(SECRET, NEVER) == \
        unknown_step.json()["error"]["message"]


def test_a_services_own_call_sees_what_its_caller_sees(platform, tenants):
    alice, mallory = tenants

    def forward(token: str, service: str) -> httpx.Response:
        with client(platform, token) as http:
            return http.post("/v1/services/probelab/forwarder/latest/forward",
                             json={"inputs": {"service": service}})

    assert forward(alice, SECRET).json()["outputs"]["value"] == "hi"
    same_as_unknown(forward(mallory, SECRET), forward(mallory, NEVER), SECRET, NEVER)


def test_a_private_dataset_answers_others_like_an_unknown_one(platform, tenants, tmp_path):
    _, mallory = tenants
    secret, never = f"{OWNER}/secret_data", f"{OWNER}/no_data"
    with client(platform, mallory) as http:
        for path in ("/v1/datasets/{}", "/v1/datasets/{}/latest", "/v1/datasets/{}/1",
                     "/v1/datasets/{}/1/files/objects/secret.txt"):
            same_as_unknown(http.get(path.format(secret)), http.get(path.format(never)),
                            secret, never)
        listed = [d["dataset"] for d in http.get("/v1/datasets").json()["datasets"]]
    assert secret not in listed
    transfer = DatasetTransfer(brass.Client(platform.url, token=mallory),
                                     progress=False)
    with pytest.raises(brass.NotFound, match=f"dataset {secret} does not exist"):
        transfer.pull(secret, tmp_path / "pulled")
    assert not (tmp_path / "pulled" / "objects").exists()


@pytest.mark.parametrize(("service", "method", "resource", "inputs"), [
    ("probelab/reader", "describe", "models", {}),
    ("probelab/writer", "append", "log", {"record": "x", "delay": 0.0, "pid_file": ""}),
])
def test_mapping_a_private_dataset_is_an_unknown_dataset(platform, tenants, service, method,
                                                         resource, inputs):
    alice, mallory = tenants
    secret, never = f"{OWNER}/secret_data", f"{OWNER}/no_data"

    def call(token: str, dataset: str) -> httpx.Response:
        with client(platform, token) as http:
            return http.post(f"/v1/services/{service}/latest/{method}", json={
                "inputs": inputs, "data_mapping": {resource: dataset}})

    same_as_unknown(call(mallory, secret), call(mallory, never), secret, never)
    if resource == "models":  # its owner may map it
        assert call(alice, secret).json()["outputs"]["labels"] == ["secret.txt"]


def test_made_public_again_it_is_visible(platform, tenants):
    alice, mallory = tenants
    with brass.Client(platform.url, token=alice) as as_alice:
        loaded = brass.build_manifest(Echo, OWNER, "later_public", "1.0.0")
        as_alice.put_json(f"/v1/services/{OWNER}/later_public/1.0.0", {
            "manifest": loaded.model_dump(mode="json"), "replicas": 0, "public": False})
    with client(platform, mallory) as http:
        assert http.get(f"/v1/services/{OWNER}/later_public").status_code == 404
    with client(platform, alice) as http:
        assert http.patch(f"/v1/services/{OWNER}/later_public",
                          json={"public": True}).json() == {
                              "service": f"{OWNER}/later_public", "public": True}
    from conftest import wait_for

    with client(platform, mallory) as http:
        wait_for(lambda: http.get(f"/v1/services/{OWNER}/later_public").status_code == 200,
                 10, what="the service to be visible")


def test_self_call_straight_onto_the_broker_hides_private_services_too(redis_server):
    """The path of workers given no gateway (Docker replicas): same answer for a private
    service as for an unknown one."""
    from brass import ServiceRef, _keys
    from brass._payloads import RedisPayloadStore
    from brass._peer import PeerCaller

    manifest = brass.build_manifest(Echo, "brokerlab", "hidden", "1.0.0")
    redis_server.hset(_keys.versions("brokerlab/hidden"), "1.0.0", manifest.to_json())
    redis_server.sadd(_keys.PRIVATE_SERVICES, "brokerlab/hidden")
    redis_server.sadd(_keys.owners("brokerlab"), "owner")
    peers = PeerCaller(redis_server, "w-private", RedisPayloadStore(redis_server))
    assert peers.resolve(ServiceRef.parse("brokerlab/hidden"), "owner").version == "1.0.0"
    with pytest.raises(brass.NotFound) as hidden:
        peers.resolve(ServiceRef.parse("brokerlab/hidden"), "stranger")
    with pytest.raises(brass.NotFound) as unknown:
        peers.resolve(ServiceRef.parse("brokerlab/never"), "stranger")
    assert hidden.value.message.replace("hidden", "never") == unknown.value.message


def test_scaling_policies_are_the_owners_and_hidden_with_the_service(platform, tenants):
    alice, mallory = tenants
    policy = {"min_replicas": 1, "max_replicas": 2}
    with client(platform, mallory) as http:
        hidden = http.put(f"/v1/services/{SECRET}/1.0.0/autoscale", json=policy)
        unknown = http.put(f"/v1/services/{NEVER}/1.0.0/autoscale", json=policy)
        same_as_unknown(hidden, unknown, SECRET, NEVER)
        public = http.put("/v1/services/brass/pointcloud_filter/1.0.0/autoscale", json=policy)
        assert public.status_code == 403, public.text          # visible, but not mallory's
        assert http.delete("/v1/services/brass/pointcloud_filter/1.0.0/autoscale"
                           ).status_code == 403
    with client(platform, alice) as http:
        mine = http.put(f"/v1/services/{SECRET}/1.0.0/autoscale", json=policy)
        assert mine.status_code == 200, mine.text
        assert f"{SECRET}@1.0.0" in http.get("/v1/autoscale").json()["policies"]
    with client(platform, mallory) as http:
        assert f"{SECRET}@1.0.0" not in http.get("/v1/autoscale").json()["policies"]
    with client(platform, alice) as http:
        assert http.delete(f"/v1/services/{SECRET}/1.0.0/autoscale").status_code == 200


def test_brass_load_service_private(platform, tenants, monkeypatch, capsys):
    from brass._cli import load_service_main

    alice, mallory = tenants
    monkeypatch.setenv("BRASS_TOKEN", alice)
    assert load_service_main([f"{OWNER}/cli_private", "--module", "brass_test_services:Echo",
                              "--version", "1.0.0", "--private", "--url", platform.url]) == 0
    assert "loaded" in capsys.readouterr().out
    with client(platform, mallory) as http:
        hidden = http.get(f"/v1/services/{OWNER}/cli_private")
        unknown = http.get(f"/v1/services/{NEVER}")
        same_as_unknown(hidden, unknown, f"{OWNER}/cli_private", NEVER)
    with client(platform, alice) as http:
        assert http.get(f"/v1/services/{OWNER}/cli_private").status_code == 200
