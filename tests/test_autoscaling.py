"""The autoscaler: its decision rule on its own, then a real ``brass up`` with local-process
replicas driven from zero to ``max_replicas`` by a deep queue and back to ``min_replicas``
when idle (tests/test_docker.py does the same with containers)."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest
from brass_test_services import Slow

import brass
from brass_registry.autoscaler import QueueLoad, ScalingPolicy, ScalingState, decide
from conftest import Platform, start_platform, stop_platform, wait_for

POLICY = ScalingPolicy(min_replicas=0, max_replicas=3, target_queue=2, target_wait_s=1,
                       idle_s=10)


def test_queue_depth_sets_replicas_within_bounds():
    state = ScalingState()
    assert decide(POLICY, 0, QueueLoad(1, 1, 0.0, 0), state, now=0) == 1
    assert decide(POLICY, 1, QueueLoad(5, 4, 0.0, 1), state, now=1) == 3
    assert decide(POLICY, 3, QueueLoad(40, 37, 0.0, 3), state, now=2) == 3  # max_replicas


def test_a_long_wait_adds_one_replica_once_the_others_are_live():
    state = ScalingState()
    assert decide(POLICY, 1, QueueLoad(2, 1, 5.0, 1), state, now=0) == 2
    assert decide(POLICY, 2, QueueLoad(2, 1, 5.0, 1), state, now=1) == 2  # one still starting


def test_scaling_down_waits_for_idle_s():
    state = ScalingState()
    idle = QueueLoad(0, 0, 0.0, 3)
    assert decide(POLICY, 3, idle, state, now=100) == 3
    assert decide(POLICY, 3, idle, state, now=109) == 3
    assert decide(POLICY, 3, QueueLoad(6, 0, 0.0, 3), state, now=109.5) == 3  # busy again
    assert decide(POLICY, 3, idle, state, now=110) == 3  # the idle clock restarted
    assert decide(POLICY, 3, idle, state, now=120) == 0


def test_policy_bounds_are_checked():
    with pytest.raises(ValueError, match="min_replicas 3 is above max_replicas 2"):
        ScalingPolicy(min_replicas=3, max_replicas=2)


@pytest.fixture(scope="module")
def bare_platform(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Platform]:
    running = start_platform(tmp_path_factory.mktemp("brass-autoscale"), args=("--no-bundled",))
    try:
        yield running
    finally:
        stop_platform(running)


def put_policy(platform: Platform, ref: str, **policy: float) -> None:
    with platform.http() as http:
        response = http.put(f"/v1/services/{ref}/autoscale", json=policy)
    assert response.status_code == 200, response.text


def desired(platform: Platform, service: str) -> int:
    with platform.http() as http:
        return int(http.get("/v1/replicas").json()["desired"].get(service, 0))


@pytest.mark.slow
def test_a_deep_queue_reaches_max_replicas_then_idle_falls_back(bare_platform):
    service = "test/autoscaled@1.0.0"
    bare_platform.load(Slow, "test/autoscaled", replicas=1)
    put_policy(bare_platform, "test/autoscaled/1.0.0", min_replicas=1, max_replicas=3,
               target_queue=1, target_wait_s=0.5, idle_s=1)
    sleeper = bare_platform.connect("brass://test/autoscaled")
    answers: list[str] = []
    errors: list[BaseException] = []
    peak: list[int] = []

    def calls() -> None:
        for _ in range(3):
            try:
                answers.append(sleeper.sleep(0.6, ""))
            except BaseException as exc:
                errors.append(exc)

    threads = [threading.Thread(target=calls) for _ in range(6)]
    for thread in threads:
        thread.start()
    wait_for(lambda: peak.append(len(bare_platform.live_workers(service))) or peak[-1] == 3,
             60, interval_s=0.1, what="three live replicas under a deep queue")
    for thread in threads:
        thread.join(timeout=120)
    assert not errors and len(answers) == 18
    assert len(set(answers)) == 3  # every replica answered calls
    wait_for(lambda: desired(bare_platform, service) == 1
             and len(bare_platform.live_workers(service)) == 1, 30, interval_s=0.1,
             what="the idle service to fall back to min_replicas")


@pytest.mark.slow
def test_at_zero_replicas_the_first_call_starts_one(bare_platform):
    service = "test/from_zero@1.0.0"
    bare_platform.load(Slow, "test/from_zero", replicas=0, wait=False)
    sleeper = bare_platform.connect("brass://test/from_zero")
    with pytest.raises(brass.ServiceUnavailable, match="no live worker"):
        sleeper.sleep(0.0, "")  # without a policy, no replica means 503
    put_policy(bare_platform, "test/from_zero/1.0.0", min_replicas=0, max_replicas=1, idle_s=1)
    assert desired(bare_platform, service) == 0 and not bare_platform.live_workers(service)
    assert sleeper.sleep(0.0, "")  # waits for the replica it started
    with bare_platform.http() as http:
        scaled = http.get("/v1/autoscale").json()
    assert scaled["policies"][service]["min_replicas"] == 0
    wait_for(lambda: desired(bare_platform, service) == 0
             and not bare_platform.live_workers(service), 30, interval_s=0.1,
             what="the idle service to go back to zero")
