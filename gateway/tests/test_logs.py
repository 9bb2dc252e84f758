"""The gateway's access log: one JSON object per call, with its request id; the lines of one
event-loop iteration go out in one write at its end."""

from __future__ import annotations

import asyncio
import io
import json

from brass_gateway.logs import AccessLog


class _Stream(io.StringIO):
    def __init__(self) -> None:
        super().__init__()
        self.writes = 0

    def write(self, text: str) -> int:
        self.writes += 1
        return super().write(text)


def _log(stream: _Stream) -> AccessLog:
    log = AccessLog(stream)
    log.enabled = True
    return log


def test_a_line_is_json_with_the_call_and_odd_names_escaped():
    stream = _Stream()
    _log(stream).write(request_id="abc123", service='ns/"odd"\nname', version="1.0.0",
                       method="détecte", status=404, duration_ms=1.23456)
    (line,) = stream.getvalue().splitlines()
    entry = json.loads(line)
    assert entry["logger"] == "brass.gateway.access" and entry["msg"] == "call"
    assert (entry["request_id"], entry["service"], entry["method"], entry["status"]) == (
        "abc123", 'ns/"odd"\nname', "détecte", 404)
    assert entry["duration_ms"] == 1.235 and isinstance(entry["ts"], float)


def test_lines_of_one_loop_iteration_go_out_in_one_write_at_its_end():
    stream = _Stream()
    log = _log(stream)

    async def calls() -> tuple[int, int]:
        for i in range(3):
            log.write(request_id=f"r{i}", service="a/b", version="1.0.0", method="m",
                      status=200, duration_ms=0.5)
        before = stream.writes
        await asyncio.sleep(0)  # the end of this iteration
        return before, stream.writes

    assert asyncio.run(calls()) == (0, 1)
    assert [json.loads(x)["request_id"] for x in stream.getvalue().splitlines()] == [
        "r0", "r1", "r2"]


def test_without_an_event_loop_a_line_is_written_at_once():
    stream = _Stream()
    _log(stream).write(request_id="r", service="a/b", version="1", method="m", status=200,
                       duration_ms=0.0)
    assert stream.writes == 1 and json.loads(stream.getvalue())["request_id"] == "r"


def test_a_disabled_log_writes_nothing():
    stream = _Stream()
    log = AccessLog(stream)
    log.enabled = False
    log.write(request_id="r", service="a/b", version="1", method="m", status=200,
              duration_ms=0.0)
    assert stream.getvalue() == ""
