"""Each service version's workers use their own Redis user, which reaches only their own keys
(and the random-id keys a request hands them): not another service's stream, nor the
catalog, nor the token digests. Probed both from inside a real worker and with a user made
by the same rules."""

from __future__ import annotations

import os
from urllib.parse import urlsplit

import pytest
import redis
from brass_test_services import Echo
from redis.backoff import NoBackoff
from redis.retry import Retry

from brass import Service, String, input, output
from brass_registry.acl import RedisAcl, worker_key_patterns, worker_username

FILTER = "brass/pointcloud_filter@1.0.0"
OTHER_STREAM = f"brass:stream:{FILTER}"


def attempts(r: redis.Redis) -> dict[str, object]:
    """What a worker's code might try against keys that are not its own."""
    return {
        "read the token digests": lambda: r.hgetall("brass:tokens"),
        "read another service's stream": lambda: r.xrange(OTHER_STREAM),
        "consume another service's requests": lambda: r.xreadgroup(
            "workers", "snoop", {OTHER_STREAM: "0"}, count=1),
        "append to another service's stream": lambda: r.xadd(OTHER_STREAM, {"id": "x"}),
        "read the catalog": lambda: r.hgetall(f"brass:service:{FILTER.split('@')[0]}:versions"),
        "become a namespace owner": lambda: r.sadd("brass:namespace:brass:owners", "snoop"),
        "read the call secret": lambda: r.get("brass:secret:calls"),
        "list keys": lambda: r.scan(0, match="brass:*"),
        "watch every command": lambda: r.execute_command("MONITOR"),
        "change its own rights": lambda: r.execute_command("ACL", "SETUSER", "x", "on"),
        "read a gateway's replies": lambda: r.xread({"brass:replies:any": "0"}),
        "make a group to read replies": lambda: r.xgroup_create("brass:replies:any", "g",
                                                                mkstream=True),
    }


class Snoop(Service):
    """Service code that tries its worker's Redis credentials on what is not its own."""

    version = "1.0.0"

    @input(String, "attempt")
    @output(String, "outcome")
    def probe(self, attempt: str) -> str:
        client = redis.Redis.from_url(os.environ["BRASS_WORKER_REDIS_URL"])
        try:
            attempts(client)[attempt]()
        except redis.exceptions.NoPermissionError:
            return "refused"
        finally:
            client.close()
        return "allowed"


@pytest.fixture(scope="module")
def snoop(platform):
    platform.load(Snoop, "acltest/snoop")
    return platform.connect("brass://acltest/snoop")


@pytest.mark.slow  # the first one loads the service
@pytest.mark.parametrize("attempt", sorted(attempts(redis.Redis())))
def test_service_code_cannot_reach_keys_that_are_not_its_own(snoop, attempt):
    assert snoop.probe(attempt) == "refused"


@pytest.fixture()
def probe_user(platform):
    """A connection as a worker user made by the platform's rules for a probe service."""
    admin = platform.redis()
    acl = RedisAcl(admin)
    url = acl.worker_url((platform.home / "redis_url").read_text().strip(),
                         "acltest/probe@1.0.0")
    client = redis.Redis.from_url(url)
    yield client
    client.close()
    admin.execute_command("ACL", "DELUSER", worker_username("acltest/probe@1.0.0"))


def test_what_a_worker_needs_is_allowed(probe_user, platform):
    own = "brass:stream:acltest/probe@1.0.0"
    platform.redis().xadd(own, {"id": "r1", "method": "m"})
    read = probe_user.xreadgroup("workers", "w1", {own: ">"}, count=1)
    entry_id = read[0][1][0][0]
    assert probe_user.xack(own, "workers", entry_id) == 1
    assert probe_user.xadd("brass:replies:gw-1", {"id": "r1", "status": "200"})
    assert probe_user.set("brass:done:acltest/probe@1.0.0:r1", "w1", nx=True, ex=60)
    assert probe_user.set("brass:payload:abc", b"data", ex=60)
    assert probe_user.get("brass:payload:abc") == b"data"
    assert probe_user.zadd("brass:workers:acltest/probe@1.0.0", {"w1": 1.0}) == 1


@pytest.mark.parametrize("attempt", sorted(attempts(redis.Redis())))
def test_a_worker_user_is_refused_the_rest(probe_user, attempt):
    with pytest.raises(redis.exceptions.NoPermissionError):
        attempts(probe_user)[attempt]()


def test_workers_of_a_version_connect_as_its_user(platform):
    platform.load(Echo, "acltest/echo")
    users = {line.partition(" user=")[2].split(" ")[0]
             for line in platform.redis().execute_command("CLIENT", "LIST").decode().splitlines()}
    assert worker_username("acltest/echo@1.0.0") in users
    assert worker_username(FILTER) in users
    rules = platform.redis().execute_command("ACL", "GETUSER", worker_username(FILTER))
    assert sorted(k.decode() for k in rules[b"keys"]) == sorted(worker_key_patterns(FILTER))
    assert b"+xread " not in rules[b"commands"] + b" " and b"+@all" not in rules[b"commands"]


def test_without_the_password_redis_answers_nothing(platform):
    socket = (platform.home / "redis_url").read_text().strip().rpartition("@")[2]
    anonymous = redis.Redis(unix_socket_path=socket, retry=Retry(NoBackoff(), 0))
    with pytest.raises(redis.exceptions.RedisError, match="(?i)auth"):
        anonymous.hgetall("brass:tokens")
    assert urlsplit((platform.home / "redis_url").read_text().strip()).password
    assert (platform.home / "redis_url").stat().st_mode & 0o077 == 0  # for the platform only


def test_bad_service_versions_get_no_user():
    with pytest.raises(ValueError, match="expected 'ns/name@1.2.3'"):
        worker_key_patterns("ns/*@1.0.0")
    with pytest.raises(ValueError, match="expected 'ns/name@1.2.3'"):
        worker_key_patterns("ns/name")


def test_call_credentials_cannot_be_forged_or_outlive_their_call():
    import time

    import brass
    from brass_registry.identity import sign_call_credential, verify_call_credential

    secret, later = b"k" * 32, int((time.time() + 60) * 1000)
    made = sign_call_credential(secret, "alice", later, ["a/b@1.0.0"])
    who = verify_call_credential(secret, made)
    assert who is not None and (who.name, who.chain, who.scopes) == (
        "alice", ("a/b@1.0.0",), frozenset({"call"}))
    assert verify_call_credential(b"x" * 32, made) is None  # another key
    mac = made.rpartition(".")[2]
    forged = sign_call_credential(b"x" * 32, "admin", later, []).removeprefix("brc1.")
    assert verify_call_credential(secret, f"brc1.{forged.rpartition('.')[0]}.{mac}") is None
    expired = sign_call_credential(secret, "alice", int(time.time() * 1000) - 1, [])
    with pytest.raises(brass.Unauthorized, match="expired with the call"):
        verify_call_credential(secret, expired)
    # names that JSON must escape, and a second credential of the same caller and route
    odd = 'o"dd\\name \u00e9'
    for deadline in (later, later + 1):
        who = verify_call_credential(secret, sign_call_credential(secret, odd, deadline,
                                                                  ["a/b@1.0.0", 'c/"d@2']))
        assert who is not None and (who.name, who.chain, who.deadline_ms) == (
            odd, ("a/b@1.0.0", 'c/"d@2'), deadline)


def test_a_call_credential_only_calls(platform):
    import secrets
    import time

    import httpx

    from brass_registry.identity import sign_call_credential

    redis = platform.redis()
    # Made by the first gateway that signs one; made here (the same way) if none has yet.
    redis.set("brass:secret:calls", secrets.token_hex(32), nx=True)
    secret = redis.get("brass:secret:calls")
    chain = ["acltest/caller@1.0.0"]
    credential = sign_call_credential(secret, "local-admin", int((time.time() + 60) * 1000),
                                      chain)
    headers = {"authorization": f"Bearer {credential}"}
    with httpx.Client(base_url=platform.url, headers=headers, timeout=60) as http:
        called = http.post(f"/v1/services/{FILTER.replace('@', '/')}/voxel_downsample", json={
            "inputs": {"point_cloud": {"xyz": [[0, 0, 0]]}, "voxel_size": 0.1}})
        assert called.status_code == 200, called.text
        assert http.get("/v1/datasets").status_code == 403  # its scope is 'call' alone
        assert http.post("/v1/tokens", json={"name": "x"}).status_code == 403
        assert http.put("/v1/services/acltest/x/1.0.0/replicas",
                        json={"replicas": 1}).status_code == 403
    back = sign_call_credential(secret, "local-admin", int((time.time() + 60) * 1000),
                                [FILTER])
    with httpx.Client(base_url=platform.url, timeout=60,
                      headers={"authorization": f"Bearer {back}"}) as http:
        cycle = http.post(f"/v1/services/{FILTER.replace('@', '/')}/voxel_downsample",
                          json={"inputs": {"point_cloud": {"xyz": [[0, 0, 0]]},
                                           "voxel_size": 0.1}})
        forged = http.get("/v1/services", headers={"authorization": "Bearer brc1.e30.00"})
    assert cycle.status_code == 400 and "call cycle refused" in cycle.text
    assert forged.status_code == 401
