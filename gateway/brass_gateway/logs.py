"""Structured logs: one JSON object per line, with the request id of the call."""

from __future__ import annotations

import json
import logging
import sys
import time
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
    tenth of a small call's CPU in the gateway."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream
        self.enabled = logging.getLogger("brass.gateway.access").isEnabledFor(logging.INFO)

    def write(self, **fields: Any) -> None:
        if not self.enabled:
            return
        line = json.dumps({"ts": round(time.time(), 3), "level": "INFO",
                           "logger": "brass.gateway.access", "msg": "call", **fields},
                          default=str)
        (self.stream or sys.stderr).write(line + "\n")
