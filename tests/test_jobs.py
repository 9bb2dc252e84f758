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
