"""``/v1/jobs/{id}``: the state, progress and result of a call made with ``?mode=job``,
and its cancellation (contract 6 of DESIGN.md)."""

from __future__ import annotations

from typing import Any

from fastapi import Request, Response

from brass import _keys
from brass._codec import Encoding, decode_binary, encode
from brass._exceptions import NotFound
from brass_registry.identity import Action, authorize

from .calls import is_request_id, reply_encoding
from .state import GatewayState

FINAL_STATES = {"succeeded", "failed", "cancelled"}


async def _job(state: GatewayState, request: Request, job_id: str) -> dict[str, str]:
    identity = await state.identify(request.headers.get("authorization"))
    authorize(identity, Action.CALL, f"job {job_id}")
    assert identity is not None
    raw = await state.redis.hgetall(_keys.job(job_id)) if is_request_id(job_id) else {}
    job = {k.decode(): v for k, v in raw.items()}
    owner = job.get("owner", b"").decode()
    if not job or (owner != identity.name and not identity.is_admin):
        raise NotFound(f"unknown job {job_id!r} (jobs are kept for "
                       f"{_keys.JOB_TTL_S // 3600} h)")
    return job  # type: ignore[return-value]


def _view(job_id: str, job: dict[str, Any]) -> dict[str, Any]:
    text = {k: v.decode() for k, v in job.items() if k != "result"}
    view: dict[str, Any] = {
        "job_id": job_id, "state": text["state"], "service": text.get("service"),
        "method": text.get("method"), "progress": float(text.get("progress") or 0),
        "message": text.get("message", ""), "created": float(text.get("created") or 0)}
    if text["state"] in FINAL_STATES and job.get("result"):
        result = decode_binary(job["result"])
        view.update(result)  # "outputs" + "meta", or "error"
        view["status"] = int(text.get("status") or 0)
    return view


async def get_job(state: GatewayState, request: Request, job_id: str) -> Response:
    job = await _job(state, request, job_id)
    answer = reply_encoding(request, Encoding.VERBOSE)
    return Response(encode(_view(job_id, job), answer), media_type=answer.value)


async def cancel_job(state: GatewayState, request: Request, job_id: str) -> Response:
    job = await _job(state, request, job_id)
    await state.redis.set(_keys.cancel(job_id), 1, ex=_keys.JOB_TTL_S)
    if job["state"] == b"queued":
        # Claimed by no worker yet: it becomes cancelled now; a worker will skip it.
        await state.redis.hset(_keys.job(job_id), "state", "cancelled")
    job = await _job(state, request, job_id)
    answer = reply_encoding(request, Encoding.VERBOSE)
    return Response(encode(_view(job_id, job), answer), status_code=202,
                    media_type=answer.value)
