"""Structured logs: one JSON object per line, with the request id of the call."""

from __future__ import annotations

import asyncio
import json
import logging
import sys
import time
from json.encoder import encode_basestring_ascii as _quote  # C, with escapes
from typing import Any

_STANDARD = set(vars(logging.makeLogRecord({})))


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {"ts": round(record.created, 3), "level": record.levelname,
                                 "logger": record.name, "msg": record.getMessage()}
        entry.update({k: v for k, v in vars(record).items() if k not in _STANDARD})
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return json.dumps(entry, default=str)


def configure(level: int = logging.INFO) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger("brass")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


class AccessLog:
    """One JSON line per call, written directly: the logging machinery costs as much as a
    tenth of a small call's CPU in the gateway. Lines written during one iteration of the
    event loop go out together at its end, in one write."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream
        self.enabled = logging.getLogger("brass.gateway.access").isEnabledFor(logging.INFO)
        self._pending: list[str] = []

    def write(self, request_id: str, service: str, version: str, method: str, status: int,
              duration_ms: float) -> None:
        """The line of one call (as ``JsonFormatter`` would write it, formatted directly:
        ``json.dumps`` took most of the time)."""
        if not self.enabled:
            return
        line = (f'{{"ts": {time.time():.3f}, "level": "INFO", "logger": "brass.gateway.access", '
                f'"msg": "call", "request_id": {_quote(request_id)}, "service": '
                f'{_quote(service)}, "version": {_quote(version)}, "method": {_quote(method)}, '
                f'"status": {status:d}, "duration_ms": {duration_ms:.3f}}}\n')
        self._pending.append(line)
        if len(self._pending) == 1:
            try:
                asyncio.get_running_loop().call_soon(self.flush)
            except RuntimeError:  # no event loop: written at once
                self.flush()

    def flush(self) -> None:
        lines, self._pending = "".join(self._pending), []
        if lines:
            stream = self.stream or sys.stderr
            stream.write(lines)
            stream.flush()
