"""Running a registered pipeline (``brass._pipeline``) for one call, in the gateway.

Steps run in waves (the steps of a wave in parallel). The first steps get the pipeline's
inputs; later steps get *references* to earlier steps' outputs, which their workers read
straight from the payload store where the earlier worker wrote them: intermediate data
never crosses the client's connection, nor is it copied through the gateway. A failing
step fails the pipeline with the step's name and its error; a step that times out is a 504
naming it, and the steps that depend on it never start. A step naming a service the caller
may not see (private to others) is a 404 before any step runs.
"""

from __future__ import annotations

import asyncio
import json
import secrets
import time
from typing import Any

from brass import _keys
from brass._codec import decode_binary, encode_binary
from brass._exceptions import BrassError, DeadlineExceeded, error_from_wire
from brass._payloads import INLINE_LIMIT
from brass._pipeline import PIPELINE_INPUTS, Constant, PipelineSpec, Step, step_order
from brass._references import ServiceRef
from brass_registry.identity import Identity

from .broker import Reply
from .state import GatewayState


class PipelineRun:
    def __init__(self, state: GatewayState, spec: PipelineSpec, rid: str, identity: Identity,
                 inputs: dict[str, Any], deadline: float,
                 mapping: dict[str, dict[str, Any]]) -> None:
        self.mapping = mapping
        self.state = state
        self.spec = spec
        self.rid = rid
        self.identity = identity
        self.inputs = inputs
        self.deadline = deadline
        self.replies: dict[str, Reply] = {}
        self.trace: dict[str, dict[str, Any]] = {}
        self.started = time.time()

    async def run(self) -> dict[str, Any]:
        """The pipeline's reply tree (``outputs`` and ``meta`` with a per-step trace)."""
        await self._check_steps()
        try:
            for wave in step_order(self.spec):
                async with asyncio.TaskGroup() as group:
                    for step in wave:
                        group.create_task(self._run_step(step))
            outputs = {out.name: self._value(out.source) for out in self.spec.outputs}
        except* BrassError as failed:
            raise failed.exceptions[0] from None
        finally:
            self._release()
        meta = {"request_id": self.rid, "service": f"{self.spec.qualified_name}@"
                f"{self.spec.version}", "method": self.spec.method, "steps": self.trace,
                "duration_ms": round((time.time() - self.started) * 1000, 3)}
        return {"outputs": outputs, "meta": meta}

    async def _check_steps(self) -> None:
        """Before any step runs: a step whose service the caller may not see (private to
        others) fails the call with the 404 of an unknown service."""
        for step in self.spec.steps:
            await self.state.catalog.resolve(ServiceRef.parse(step.service), self.identity)

    async def _run_step(self, step: Step) -> None:
        left = self.deadline - time.time()
        timeout = min(left, step.timeout_s or left)
        if timeout <= 0:
            raise DeadlineExceeded(f"pipeline step {step.name!r} did not start before the "
                                   "pipeline's deadline", step=step.name)
        rid = f"{self.rid}{secrets.token_hex(4)}"
        body = encode_binary({"inputs": {name: self._wire(wire)
                                         for name, wire in step.inputs.items()}})
        declared = {r.name for r in (await self.state.catalog.resolve(
            ServiceRef.parse(step.service), self.identity)).data_resources}
        mapping = {k: v for k, v in self.mapping.items() if k in declared}
        deadline_ms = int((time.time() + timeout) * 1000)
        chain = [*self.identity.chain, f"{self.spec.qualified_name}@{self.spec.version}",
                 step.service]
        fields: dict[str, Any] = {
            _keys.F_ID: rid, _keys.F_METHOD: step.method, _keys.F_MAPPING: json.dumps(mapping),
            _keys.F_IDENTITY: self.identity.name, _keys.F_KEEP_REPLY: "1",
            _keys.F_DEADLINE: deadline_ms, _keys.F_CHAIN: json.dumps(chain),
            _keys.F_CALL_AS: await self.state.call_credential(self.identity, deadline_ms,
                                                              chain)}
        if len(body) > INLINE_LIMIT:
            fields[_keys.F_BODY_REF] = self.state.payloads.put(body)
        else:
            fields[_keys.F_BODY] = body
        began = time.time()
        try:
            await self.state.broker.require_live_worker(step.service)
            reply = await self.state.broker.call(step.service, rid, fields, timeout)
        except BrassError as exc:
            raise type(exc)(f"pipeline step {step.name!r} ({step.service}.{step.method}): "
                            f"{exc.message}", step=step.name, **exc.details) from None
        self.replies[step.name] = reply
        self.trace[step.name] = {"service": step.service, "method": step.method,
                                 "start_ms": round((began - self.started) * 1000, 3),
                                 "duration_ms": round((time.time() - began) * 1000, 3),
                                 "status": reply.status}
        if reply.status != 200:
            error = error_from_wire(decode_binary(self._reply_bytes(reply)), reply.status)
            raise type(error)(f"pipeline step {step.name!r} ({step.service}.{step.method}) "
                              f"failed: {error.message}", step=step.name, **error.details)

    def _wire(self, wire: str | Constant) -> Any:
        if isinstance(wire, Constant):
            return wire.const
        source, _, field = wire.partition(".")
        if source == PIPELINE_INPUTS:
            return self.inputs[field]
        reply = self.replies[source]
        if reply.body_ref:
            return {"$ref": {"payload": reply.body_ref, "output": field}}
        return decode_binary(self._reply_bytes(reply))["outputs"][field]

    def _value(self, wire: str) -> Any:
        source, _, field = wire.partition(".")
        if source == PIPELINE_INPUTS:
            return self.inputs[field]
        return decode_binary(self._reply_bytes(self.replies[source]))["outputs"][field]

    def _reply_bytes(self, reply: Reply) -> Any:
        if reply.body_ref:
            return self.state.payloads.get(reply.body_ref)
        return reply.body or b""

    def _release(self) -> None:
        for reply in self.replies.values():
            if reply.body_ref:
                self.state.payloads.delete(reply.body_ref)
