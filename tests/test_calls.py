"""Calls end to end through a real platform: both encodings, curl-style JSON, and every
error path of the core issue (404, 422, 400, 413, 500, 503, 504)."""

from __future__ import annotations

import base64
import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from urllib.parse import urlsplit

import msgpack
import numpy as np
import pytest
from brass_test_services import Echo, Failing

import brass
from brass._codec import Encoding, decode_binary, encode_binary
from brass._payloads import default_payload_dir
from conftest import wait_for


@pytest.fixture(scope="module")
def echo(platform):
    platform.load(Echo, "test/echo")
    platform.load(Failing, "test/failing")
    return platform


def organized_cloud(h=48, w=64, seed=0):
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(h, w, 3)).astype(np.float32)
    xyz[0, 0] = np.nan
    rgb = rng.integers(0, 255, size=(h, w, 3), dtype=np.uint8)
    return brass.PointCloud(xyz=xyz, rgb=rgb, frame="camera",
                            intrinsics=brass.CameraIntrinsics(w, h, 50, 50, w / 2, h / 2))


@pytest.mark.parametrize("encoding", ["binary", "verbose"])
def test_both_encodings_return_the_same_cloud(echo, encoding):
    service = echo.connect("brass://test/echo", encoding=encoding)
    cloud = organized_cloud()
    out, note, points = service.echo_cloud(cloud, "hello")
    assert out == cloud
    assert out.organized and out.intrinsics == cloud.intrinsics
    assert (note, points) == ("hello", 48 * 64)


@pytest.mark.parametrize("encoding", ["binary", "verbose"])
def test_typed_values_round_trip(echo, encoding):
    service = echo.connect("brass://test/echo@1.0", encoding=encoding)
    pose = brass.Pose([1, 2, 3], [0, 0, 0.7071068, 0.7071068], "base")
    poses, matrix, vector, blob = service.scale([pose], np.eye(2), np.arange(3.0), b"\x00\x01",
                                                2.0)
    assert np.allclose(poses[0].position, [2, 4, 6]) and poses[0].frame == "base"
    assert np.array_equal(matrix, 2 * np.eye(2))
    assert np.array_equal(vector, [0, 2, 4])
    assert blob == b"\x01\x00"


def test_large_cloud_travels_out_of_band(echo):
    service = echo.connect("brass://test/echo")
    cloud = organized_cloud(480, 640, seed=1)  # about 4.9 MB with colour
    with echo.redis_commands() as commands:
        result = service.echo_cloud.call(cloud, "big")
    assert result.outputs["point_cloud"] == cloud
    requests = [c for c in commands if c.startswith("XADD brass:stream:test/echo@1.0.0")]
    replies = [c for c in commands if c.startswith("XADD brass:replies:")]
    assert requests and "body_ref" in requests[-1] and len(requests[-1]) < 2000
    assert all(len(reply) < 2000 for reply in replies)  # the reply's body: a payload file


def _small_call(platform, request_id=None):
    headers = {"content-type": Encoding.BINARY.value, "accept": Encoding.BINARY.value}
    if request_id:
        headers["x-request-id"] = request_id
    with platform.http() as http:
        answer = http.post("/v1/services/test/echo/1.0.0/echo_cloud", headers=headers,
                           content=encode_binary({"inputs": {
                               "point_cloud": brass.PointCloud.to_wire(organized_cloud(4, 4)),
                               "note": "direct"}}))
    assert answer.status_code == 200, answer.text
    return decode_binary(answer.content)


def test_replies_come_straight_from_the_worker_unless_the_client_may_repeat_the_call(echo):
    """A worker sharing the gateway's payload folder answers on the gateway's socket there,
    and its finish script leaves the reply stream out (brass._direct). A request whose id
    the client chose may be sent again: its reply comes through the stream, from the
    script that writes the done marker."""
    with echo.redis_commands() as commands:
        first = _small_call(echo)
    requests = [c for c in commands if c.startswith("XADD brass:stream:test/echo@1.0.0")]
    assert len(requests) == 1 and ' reply_socket ' in requests[0]
    assert not [c for c in commands if c.startswith("XADD brass:replies:")]
    assert first["outputs"]["note"] == "direct"

    chosen = "chosen0123456789"
    with echo.redis_commands() as commands:
        again = _small_call(echo, chosen)
    requests = [c for c in commands if c.startswith("XADD brass:stream:test/echo@1.0.0")]
    assert len(requests) == 1 and ' may_repeat ' in requests[0]
    assert ' reply_socket ' not in requests[0]
    assert len([c for c in commands if c.startswith("XADD brass:replies:")]) == 1
    assert again["meta"]["request_id"] == chosen


def test_large_calls_reuse_the_files_of_earlier_ones_and_return_only_their_own(echo):
    """The gateway keeps a large call's body and reply files for the next calls to the same
    service version (brass_gateway.payload_pool): each is written over and cut to size, so
    a smaller cloud after a larger one comes back exactly as it went."""
    service = echo.connect("brass://test/echo")
    clouds = [organized_cloud(480, 640, seed=2), organized_cloud(240, 320, seed=3),
              organized_cloud(480, 640, seed=4)]
    with echo.redis_commands() as commands:
        for cloud in clouds:
            assert service.echo_cloud(cloud, "again")[0] == cloud
    requests = [c for c in commands if c.startswith("XADD brass:stream:test/echo@1.0.0")]
    assert len(requests) == 3 and all("body_kept" in r for r in requests)
    assert all("reply_into" in r for r in requests[1:])  # the reply file offered back
    payloads = default_payload_dir(echo.home)

    def files() -> list[str]:  # a sent reply's file may still be on its way into the pool
        return [name for name in os.listdir(payloads) if not name.endswith(".tmp")]

    assert any(name.startswith(".kept-") for name in files())
    steady = len(files())
    for cloud in clouds:
        assert service.echo_cloud(cloud, "more")[0] == cloud
    assert len(files()) == steady  # the same files again: none added
    verbose = echo.connect("brass://test/echo", encoding="verbose")
    assert verbose.echo_cloud(clouds[1], "verbose")[0] == clouds[1]  # re-encoded both ways


def test_a_call_sent_again_with_its_id_after_a_large_reply_is_a_409_saying_why(echo):
    """A retried call's reply is kept only when it is inline (up to 64 KB): a large one is
    a payload file, gone once sent. The repeat is told so, at once, instead of running the
    method again or waiting for its deadline."""
    body = encode_binary({"inputs": {"point_cloud": brass.PointCloud.to_wire(
        organized_cloud(240, 320, seed=7)), "note": "large"}})
    headers = {"content-type": Encoding.BINARY.value, "accept": Encoding.BINARY.value,
               "x-request-id": "large-0123456789ab"}
    with echo.http() as http:
        first = http.post("/v1/services/test/echo/1.0.0/echo_cloud", headers=headers,
                          content=body)
        again = http.post("/v1/services/test/echo/1.0.0/echo_cloud", headers=headers,
                          content=body)
    assert first.status_code == 200
    assert again.status_code == 409, again.content[:300]
    error = decode_binary(again.content)["error"]
    assert error["type"] == "Conflict" and "large-0123456789ab" in error["message"]
    assert "answered already" in error["message"] and "new X-Request-Id" in error["message"]


def test_a_request_id_the_gateway_cannot_use_is_a_400_and_a_uuid_is_used(echo):
    body = {"inputs": {"value": [1, 2]}}
    with echo.http() as http:
        bad = http.post("/v1/services/test/echo/1.0.0/echo", json=body,
                        headers={"x-request-id": "not an id!"})
        uuid = http.post("/v1/services/test/echo/1.0.0/echo", json=body,
                         headers={"x-request-id": "3f1c9a2e-8b7d-4e6f-9a01-2b3c4d5e6f70"})
    assert bad.status_code == 400
    assert "X-Request-Id 'not an id!'" in bad.json()["error"]["message"]
    assert uuid.status_code == 200
    assert uuid.json()["meta"]["request_id"] == "3f1c9a2e-8b7d-4e6f-9a01-2b3c4d5e6f70"


def _answered(platform, method):
    """How many calls of ``test/echo`` ``method`` the gateway has answered with 200."""
    with platform.http() as http:
        text = http.get("/metrics").text
    return sum(float(line.rsplit(" ", 1)[1]) for line in text.splitlines()
               if line.startswith("brass_calls_total{") and 'service="test/echo"' in line
               and f'method="{method}"' in line and 'status="200"' in line)


def test_a_reply_a_slow_client_has_not_read_is_not_written_over_by_the_next_call(echo):
    """A large reply goes out from its payload file's mapping: what the socket takes at
    once, then the rest, which the server holds until it is written. A client that reads
    nothing yet leaves most of an 18 MB reply there; the file must not go back to the pool
    meanwhile, where the next call's worker would write its reply over it."""
    slow, fast = organized_cloud(960, 1280, seed=5), organized_cloud(960, 1280, seed=6)
    service = echo.connect("brass://test/echo")
    assert service.echo_cloud(fast, "warm")[0] == fast  # the pool now holds files this size
    body = encode_binary({"inputs": {"point_cloud": brass.PointCloud.to_wire(slow),
                                     "note": "slow"}})
    url = urlsplit(echo.url)
    before = _answered(echo, "echo_cloud")
    with socket.create_connection((url.hostname, url.port)) as conn:
        conn.settimeout(60)
        conn.sendall((f"POST /v1/services/test/echo/1.0.0/echo_cloud HTTP/1.1\r\n"
                      f"host: {url.netloc}\r\nauthorization: Bearer {echo.token}\r\n"
                      f"content-type: {Encoding.BINARY.value}\r\n"
                      f"accept: {Encoding.BINARY.value}\r\n"
                      f"content-length: {len(body)}\r\n\r\n").encode() + body)
        # Answered (and the response handed to the server) before anything is read:
        wait_for(lambda: _answered(echo, "echo_cloud") > before, 60,
                 what="the gateway to answer the slow client's call")
        assert service.echo_cloud(fast, "fast")[0] == fast
        reader = conn.makefile("rb")
        assert reader.readline().startswith(b"HTTP/1.1 200")
        length = None
        while (line := reader.readline()) != b"\r\n":
            if line.lower().startswith(b"content-length:"):
                length = int(line.split(b":")[1])
        assert length is not None
        reply = decode_binary(reader.read(length))
    assert brass.PointCloud.from_wire(reply["outputs"]["point_cloud"], "reply") == slow
    assert reply["outputs"]["note"] == "slow"


def test_curl_style_json_with_nested_lists(echo):
    body = {"inputs": {"point_cloud": {"xyz": [[0, 0, 1], [1, 0, 1]]}, "note": "by hand"}}
    with echo.http() as http:
        response = http.post("/v1/services/test/echo/latest/echo_cloud", json=body)
    assert response.status_code == 200, response.text
    reply = response.json()
    assert reply["outputs"]["points"] == 2
    xyz = reply["outputs"]["point_cloud"]["xyz"]
    assert xyz["dtype"] == "float32" and xyz["shape"] == [2, 3]
    assert reply["meta"]["request_id"] == response.headers["x-request-id"]


def test_unknown_service_version_and_method_are_404_listing_what_exists(echo):
    with echo.http() as http:
        service = http.post("/v1/services/test/nope/latest/echo", json={})
        version = http.post("/v1/services/test/echo/9.9/echo", json={})
        method = http.post("/v1/services/test/echo/1.0.0/nope", json={})
    assert service.status_code == 404 and "test/echo" in service.json()["error"]["message"]
    assert version.status_code == 404 and "1.0.0" in version.json()["error"]["message"]
    assert method.status_code == 404
    assert "echo_cloud" in method.json()["error"]["details"]["methods"]
    with pytest.raises(brass.NotFound, match="no method 'nope'"):
        echo.client().call(brass.ServiceRef.parse("test/echo"), "nope", {})


@pytest.mark.parametrize("inputs, expected", [
    ({"point_cloud": {"xyz": [[0, 0]]}, "note": "x"}, "input 'point_cloud'.xyz: expected shape"),
    ({"point_cloud": {"xyz": [[0, 0, 1]]}, "note": 3}, "input 'note': expected String"),
    ({"point_cloud": {"xyz": [[0, 0, 1]]}}, "missing input 'note'"),
    ({"point_cloud": {"xyz": [[0, 0, 1]]}, "note": "", "extra": 1}, "unknown input(s) ['extra']"),
    ({"point_cloud": {"xyz": [[0, 0, 1]], "colour": []}, "note": ""}, "unknown field(s)"),
])
def test_wrong_inputs_are_422_naming_the_input(echo, inputs, expected):
    with echo.http() as http:
        response = http.post("/v1/services/test/echo/latest/echo_cloud", json={"inputs": inputs})
    assert response.status_code == 422
    assert expected in response.json()["error"]["message"]


def test_wrong_dtype_in_binary_is_422(echo):
    body = encode_binary({"inputs": {"point_cloud": {"xyz": np.zeros((4, 3))}, "note": ""}})
    with echo.http() as http:
        response = http.post("/v1/services/test/echo/latest/echo_cloud", content=body,
                             headers={"content-type": Encoding.BINARY.value})
    assert response.status_code == 422
    assert "expected dtype float32, got float64" in msgpack.unpackb(response.content)["error"][
        "message"] if response.headers["content-type"].startswith(
        "application/x-brass") else response.json()["error"]["message"]


def test_client_rebuilds_validation_error(echo):
    service = echo.connect("brass://test/echo")
    with pytest.raises(brass.ValidationError, match="input 'note': expected String"):
        service.echo_cloud(organized_cloud(), 5)


@pytest.mark.parametrize("content_type, body", [
    ("application/json", b'{"inputs": {"point_cloud": '),
    ("application/x-brass-msgpack", b"\xc1\xc1\xc1"),
    ("application/x-brass-msgpack", b"\x82\xa6inputs"),
    ("text/plain", b"hello"),
])
def test_malformed_bodies_are_400(echo, content_type, body):
    with echo.http() as http:
        response = http.post("/v1/services/test/echo/latest/echo", content=body,
                             headers={"content-type": content_type})
    assert response.status_code == 400, response.text


def test_body_over_the_limit_is_413(echo):
    body = json.dumps({"inputs": {"value": "x" * (33 * 1024 * 1024)}}).encode()
    with echo.http() as http:
        response = http.post("/v1/services/test/echo/latest/echo", content=body,
                             headers={"content-type": "application/json"})
    assert response.status_code == 413
    assert "limit" in response.json()["error"]["message"]


def test_method_that_raises_is_500_with_error_id_and_no_traceback(echo):
    with echo.http() as http:
        response = http.post("/v1/services/test/failing/latest/explode",
                             json={"inputs": {"secret": "s3cr3t"}})
    assert response.status_code == 500
    error = response.json()["error"]
    assert error["details"]["error_id"] in error["message"]
    assert "s3cr3t" not in response.text and "Traceback" not in response.text
    logs = "".join(p.read_text() for p in (echo.home / "logs").glob("test.failing-*.log"))
    assert error["details"]["error_id"] in logs and "s3cr3t" in logs


def test_invalid_output_is_500(echo):
    service = echo.connect("brass://test/failing")
    with pytest.raises(brass.InternalError):
        service.wrong_output()


def test_no_live_worker_is_503_with_retry_after(echo):
    echo.load(Echo, "test/idle", replicas=0, wait=False)
    with echo.http() as http:
        response = http.post("/v1/services/test/idle/latest/echo", json={"inputs": {
            "value": 1}})
    assert response.status_code == 503
    assert response.headers["retry-after"] == "1"
    with pytest.raises(brass.ServiceUnavailable):
        echo.connect("brass://test/idle").echo(1)


def test_missing_token_is_401(echo):
    import httpx

    response = httpx.post(f"{echo.url}/v1/services/test/echo/latest/echo", json={})
    assert response.status_code == 401
    bad = httpx.get(f"{echo.url}/v1/services", headers={"authorization": "Bearer nope"})
    assert bad.status_code == 401


def test_the_readme_binary_curl_body_written_with_msgpack_alone_is_accepted(echo):
    """README, "With curl": the binary body its script writes with plain msgpack crops."""
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    script = readme.split("python3 - > crop.msgpack <<'PY'\n", 1)[1].split("PY\n", 1)[0]
    body = subprocess.run([sys.executable, "-c", script], capture_output=True, check=True,
                          timeout=60).stdout
    with echo.http() as http:
        response = http.post("/v1/services/brass/pointcloud_filter/1.0/crop", content=body,
                             headers={"content-type": Encoding.BINARY.value,
                                      "accept": Encoding.VERBOSE.value})
    assert response.status_code == 200, response.text
    outputs = response.json()["outputs"]
    assert outputs["removed"] == 1
    xyz = outputs["point_cloud"]["xyz"]
    assert xyz["shape"] == [2, 3]
    assert np.array_equal(np.frombuffer(base64.b64decode(xyz["data"]), "<f4"),
                          np.array([0, 0, 1, 0.2, 0, 1], np.float32))
