"""schemathesis against the gateway's own OpenAPI schema: generated requests, including
binary bodies for the call endpoint, must never get a 5xx. A short run here; ``make fuzz``
runs thousands of requests.

Control-plane writes (PUT: loading services and pipelines, uploads) are left out: a
generated manifest that asks for 64 replicas would start 64 worker processes.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from brass_test_services import Echo

EXAMPLES = int(os.environ.get("BRASS_FUZZ_EXAMPLES", "8"))


@pytest.mark.slow
def test_generated_requests_never_get_a_server_error(platform, tmp_path):
    schemathesis = Path(sys.executable).with_name("schemathesis")
    if not schemathesis.exists():
        pytest.fail("schemathesis is not installed (make install installs it)")
    platform.load(Echo, "test/fuzzed")
    done = subprocess.run(
        [str(schemathesis), "run", f"{platform.url}/openapi.json",
         "--checks", "not_a_server_error", "--max-examples", str(EXAMPLES),
         "--exclude-method", "PUT", "--exclude-method", "DELETE",
         "--header", f"Authorization: Bearer {platform.token}",
         "--workers", "1", "--generation-deterministic", "--no-color",
         "--report", "junit", "--report-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=1200)
    summary = done.stdout[-3000:]
    assert done.returncode == 0, summary
    assert " generated, " in summary and "failed" not in summary.split("Test cases:")[-1]
    assert platform.process.poll() is None  # the platform survived
    shutil.rmtree(tmp_path, ignore_errors=True)
