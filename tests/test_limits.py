"""Limits: a token over its rate gets 429 with Retry-After; a service version with too many
waiting requests refuses new ones with 503 instead of queueing without bound; a deadline over
the cap is refused."""

from __future__ import annotations

import pytest
from brass_test_services import Echo, Slow

from conftest import start_platform, stop_platform, wait_for


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    running = start_platform(tmp_path_factory.mktemp("limited"),
                             {"BRASS_RATE_PER_S": "5", "BRASS_RATE_BURST": "5",
                              "BRASS_MAX_QUEUE": "2", "BRASS_MAX_TIMEOUT_S": "2"},
                             args=("--no-bundled",))
    try:
        running.load(Echo, "test/limited_echo")
        running.load(Slow, "test/limited_slow")
        yield running
    finally:
        stop_platform(running)


def robot_token(platform) -> str:
    import os
    import subprocess
    import sys

    env = {**os.environ, "BRASS_HOME": str(platform.home), "BRASS_URL": platform.url}
    made = subprocess.run([sys.executable, "-m", "brass._cli", "token", "create", "robot"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert made.returncode == 0, made.stderr
    return made.stdout.split()[0]


def test_rate_limit_is_429_with_retry_after(limited):
    import httpx

    statuses = []
    with httpx.Client(base_url=limited.url, headers={
            "authorization": f"Bearer {robot_token(limited)}"}) as http:
        for _ in range(12):
            response = http.post("/v1/services/test/limited_echo/latest/echo",
                                 json={"inputs": {"value": 1}})
            statuses.append(response.status_code)
            if response.status_code == 429:
                assert int(response.headers["retry-after"]) >= 1
                assert "rate" in response.json()["error"]["message"]
                break
    assert statuses[0] == 200 and statuses[-1] == 429


def test_admins_are_not_rate_limited(limited):
    with limited.http() as http:
        statuses = {http.post("/v1/services/test/limited_echo/latest/echo",
                              json={"inputs": {"value": 1}}).status_code for _ in range(12)}
    assert statuses == {200}


def test_full_queue_is_503_not_unbounded(limited):
    import brass

    service = limited.connect("brass://test/limited_slow")

    def refused() -> bool:
        try:
            service.sleep.submit(5.0, "")
        except brass.RateLimited:
            return False  # the test's own token is rate limited: try again shortly
        except brass.ServiceUnavailable as exc:
            return "requests waiting" in exc.message
        return False

    assert wait_for(refused, 60, interval_s=0.25, what="the queue bound to refuse new requests")


def test_deadline_is_capped(limited):

    service = limited.connect("brass://test/limited_slow", timeout_s=120)
    assert wait_for(lambda: _capped(service), 60, interval_s=0.25, what="a capped deadline")


def _capped(service) -> bool:
    import brass

    try:
        service.sleep(6.0, "")
    except brass.RateLimited:
        return False
    except brass.ServiceUnavailable:
        return False  # the queue test's jobs are still waiting
    except brass.DeadlineExceeded as exc:
        return "within 2 s" in exc.message
    return False
