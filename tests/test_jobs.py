"""Any method can run as a job: a job id at once, progress while it runs, the result at
the end, and cancellation (contract 6 of DESIGN.md)."""

from __future__ import annotations

import pytest
from brass_test_services import Slow

import brass
from conftest import wait_for


@pytest.fixture(scope="module")
def slow(platform):
    platform.load(Slow, "test/slow_jobs")
    return platform.connect("brass://test/slow_jobs")


def test_job_reports_progress_and_result(slow):
    job = slow.sleep.submit(1.0, "")
    seen = wait_for(lambda: (view := job.status())["state"] == "running"
                    and 0 < view["progress"] < 1 and view, 30, what="progress")
    assert seen["message"].startswith("step ")
    progress: list[float] = []
    result = job.wait(timeout_s=60, on_progress=lambda f, _: progress.append(f))
    assert result.values().isdigit()
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert job.status()["state"] == "succeeded"


def test_running_job_can_be_cancelled(slow):
    job = slow.sleep.submit(20.0, "")
    wait_for(lambda: job.status()["state"] == "running", 30, what="the job to start")
    job.cancel()
    with pytest.raises(brass.Cancelled):
        job.wait(timeout_s=30)
    assert job.status()["state"] == "cancelled"


def test_unknown_job_is_404(platform):
    with platform.client() as client, pytest.raises(brass.NotFound, match="unknown job"):
        client.job("0123456789abcdef")


def test_job_over_plain_http(platform, slow):
    with platform.http() as http:
        response = http.post("/v1/services/test/slow_jobs/latest/sleep?mode=job",
                             json={"inputs": {"seconds": 0.1, "pid_file": ""}})
        assert response.status_code == 202
        job_id = response.json()["job_id"]
        view = wait_for(lambda: (v := http.get(f"/v1/jobs/{job_id}").json())["state"]
                        == "succeeded" and v, 30, what="the job to finish")
    assert view["progress"] == 1.0 and view["outputs"]["worker_pid"].isdigit()


def test_a_job_submitted_again_with_its_id_is_not_queued_twice_nor_taken(platform, slow):
    """A retried submission with the client's id points at the same job; the id of someone
    else's job is a 409, and the job stays its owner's."""
    from brass_registry.identity import TokenStore

    other = TokenStore(platform.redis()).create_sync("jobs-other", {"call"})
    body = {"inputs": {"seconds": 0.1, "pid_file": ""}}
    url = "/v1/services/test/slow_jobs/latest/sleep?mode=job"
    with platform.http() as http:
        first = http.post(url, json=body, headers={"x-request-id": "myjob0123456789"})
        assert first.status_code == 202 and first.json()["job_id"] == "myjob0123456789"
        wait_for(lambda: http.get("/v1/jobs/myjob0123456789").json()["state"] == "succeeded",
                 30, what="the job to finish")
        again = http.post(url, json=body, headers={"x-request-id": "myjob0123456789"})
        assert again.status_code == 202
        assert again.json() == {"job_id": "myjob0123456789", "state": "succeeded",
                                "url": "/v1/jobs/myjob0123456789"}
        taken = http.post(url, json=body, headers={"x-request-id": "myjob0123456789",
                                                   "authorization": f"Bearer {other}"})
        assert taken.status_code == 409 and "is taken" in taken.json()["error"]["message"]
        assert http.get("/v1/jobs/myjob0123456789").json()["state"] == "succeeded"


def test_a_call_that_missed_its_deadline_in_the_queue_runs_when_sent_again(platform):
    """A call that failed before its method started keeps no answer to replay: the worker
    was busy, the call's deadline passed in the queue; sent again with its id, it runs."""
    import threading

    from brass import _keys

    platform.load(Slow, "test/slow_late")
    service, rid = "test/slow_late@1.0.0", "late0123456789ab"
    url = "/v1/services/test/slow_late/1.0.0/sleep"
    busy = threading.Thread(target=lambda: platform.connect("brass://test/slow_late").sleep(
        3.0, ""))
    busy.start()
    try:
        with platform.http() as http:
            wait_for(lambda: platform.redis().xpending(_keys.stream(service), _keys.GROUP)[
                "pending"] == 1, 30, what="a worker to take the busy call")
            late = http.post(url, json={"inputs": {"seconds": 0.0, "pid_file": ""},
                                        "timeout_s": 0.5}, headers={"x-request-id": rid})
            assert late.status_code == 504
            redis = platform.redis()
            wait_for(lambda: redis.xlen(_keys.stream(service)) == 0
                     and not redis.exists(_keys.done(service, rid)), 30,
                     what="the late call to be answered and its marker to lapse")
            again = http.post(url, json={"inputs": {"seconds": 0.0, "pid_file": ""}},
                              headers={"x-request-id": rid})
        assert again.status_code == 200, again.text
        assert again.json()["outputs"]["worker_pid"].isdigit()
    finally:
        busy.join(timeout=30)
