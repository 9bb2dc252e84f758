"""Answers kept for calls sent again with their id (DESIGN.md: request ids make retries
idempotent).

A request whose id the client chose may come again once answered (a retry). Its ``done``
marker then keeps the answer: msgpack ``[caller, method, status, body]`` after ``ANSWER``,
when the body is at most ``KEPT_ANSWER_BYTES``; a repeat by the same caller of the same
method gets the same reply without the method running again. A call that failed before its
method started (its deadline passed in the queue, its job was cancelled) keeps its marker
for ``NOT_STARTED_TTL_S`` only: retried, it runs.
"""

from __future__ import annotations

from typing import Any

import msgpack

from . import _keys
from ._codec import decode_binary
from ._exceptions import Conflict

ANSWER = b"answer:"
KEPT_ANSWER_BYTES = 16 * 1024
NOT_STARTED_TTL_S = 2


def done_marker(fields: dict[str, bytes], status: int, tree: dict[str, Any], body: bytes,
                worker_id: str) -> tuple[str | bytes, int]:
    """The done marker of a request answered with ``status`` and ``tree`` (``body`` its
    inline encoding, empty when it went as a payload file), and the marker's time to live.
    Only requests with a client's id (not jobs) keep their answer."""
    if fields.get(_keys.F_MAY_REPEAT) != b"1" or fields.get(_keys.F_JOB) == b"1":
        return worker_id, _keys.DONE_TTL_S
    if not_started(tree):
        return worker_id, NOT_STARTED_TTL_S
    if body and len(body) <= KEPT_ANSWER_BYTES:
        return ANSWER + msgpack.packb([_caller(fields), _method(fields), status, body],
                                      use_bin_type=True), _keys.DONE_TTL_S
    return worker_id, _keys.DONE_TTL_S


def kept_answer(marker: bytes, fields: dict[str, bytes],
                service: str) -> tuple[int, dict[str, Any]]:
    """What a repeat (``fields``) of an answered request gets: the kept answer if it is the
    same caller's call of the same method, else a 409 that says why."""
    kept = msgpack.unpackb(marker[len(ANSWER):]) if marker.startswith(ANSWER) else None
    if kept is not None and kept[:2] == [_caller(fields), _method(fields)]:
        return kept[2], decode_binary(kept[3])
    rid = fields[_keys.F_ID].decode()
    why = (f"its reply was not kept (only replies up to {KEPT_ANSWER_BYTES} bytes are)"
           if kept is None else "by another caller or for another method")
    exc = Conflict(f"request id {rid} of {service} was answered already, {why}: send the "
                   "call with a new X-Request-Id to run it", request_id=rid)
    return exc.status, {"error": exc.to_wire()}


def not_started(tree: dict[str, Any]) -> bool:
    """Whether ``tree`` is the error of a call whose method never started."""
    error = tree.get("error")
    return isinstance(error, dict) and error.get("details", {}).get("started") is False


def _caller(fields: dict[str, bytes]) -> str:
    return fields.get(_keys.F_IDENTITY, b"").decode()


def _method(fields: dict[str, bytes]) -> str:
    return fields[_keys.F_METHOD].decode()
