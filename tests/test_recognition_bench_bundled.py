"""The bundled recognition benchmark out of the box: ``brass up`` prepares its model library
and scenes in the background (from the YCB scans that ship with brass_datasets), says so
while it does, and then ``brass bench run`` scores the bundled recognizer on it through the
gateway."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from brass_datasets.cli import main as datasets_main
from brass_datasets.results import RESULTS_DATASET
from conftest import start_platform, stop_platform, wait_for

CHALLENGE = "brass/instance_recognition_challenge_bench"
MODELS = "brass/instance_recognition_ycb_models"


@pytest.mark.slow
@pytest.mark.timeout(2400)
def test_recognition_benchmark_is_prepared_then_runs(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    home = tmp_path / "home"
    home.mkdir()
    running = start_platform(home, {"BRASS_PREPARE_BUNDLED": "1"})
    try:
        with running.http() as http:
            early = http.get(f"/v1/datasets/{CHALLENGE}/latest")
            assert early.status_code == 404, early.text  # training takes minutes
            assert "still being prepared" in early.text

            def prepared() -> bool:
                if (home / "bundled_pending").exists():
                    return False
                return http.get(f"/v1/datasets/{CHALLENGE}/latest").status_code == 200

            wait_for(prepared, 2000, what="the recognition benchmark to be prepared "
                     f"(log: {home / 'logs/bundled.log'})")
            log = (home / "logs/bundled.log").read_text()
            assert f"ready: {MODELS}" in log and f"ready: {CHALLENGE}" in log, log
            models = http.get(f"/v1/datasets/{MODELS}/latest").json()
            assert "objects/library.json" in models["files"]
            assert "objects/plastic_apple/model.json" in models["files"]

        monkeypatch.setenv("BRASS_TOKEN", running.token)
        monkeypatch.setenv("BRASS_HOME", str(tmp_path / "client"))
        code = datasets_main(["bench", "run", "--service", "brass/instance_recognition",
                              "--dataset", CHALLENGE, "-q", "--concurrency", "2",
                              "--timeout", "300"], running.url)
        out = capsys.readouterr().out
        assert code == 0, out
        assert "12 cases, 0 failed" in out, out
        with running.http() as http:
            results = http.get(f"/v1/datasets/{RESULTS_DATASET}/latest").json()
            stored = [p for p in results["files"]
                      if p.startswith("results/instance_recognition_challenge/")]
            assert stored
            record: dict[str, Any] = http.get(
                f"/v1/datasets/{RESULTS_DATASET}/latest/files/{stored[-1]}").json()
        result = record["result"]
        print("bundled recognition benchmark, challenge split:", result["metrics"],
              result["latency"])
        assert result["metrics"]["answered"] == 1.0
        # The recognizer finds objects (a broken library would report none, or all).
        assert result["metrics"]["precision"] > 0.5 and result["metrics"]["recall"] > 0.2
        assert len(result["outcomes"]) == 12
    finally:
        stop_platform(running)
