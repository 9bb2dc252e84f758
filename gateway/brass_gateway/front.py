"""The gateway's ASGI entry point: method calls go straight to ``calls.handle_call``;
every other request (listings, jobs, docs, metrics, the registry's API) goes to the FastAPI
application.

Calls are the hot path. FastAPI's middleware stack, routing and parameter solving cost more
CPU than the rest of a small call, and a gateway process is CPU-bound under load, so calls
skip them; errors are rendered by the same ``error_response`` the FastAPI handlers use.
"""

from __future__ import annotations

import logging
import secrets
from typing import Any

from fastapi import FastAPI
from starlette.requests import Request

from brass._exceptions import BrassError, InternalError

from . import calls
from .app import error_response

log = logging.getLogger("brass.gateway")


class GatewayASGI:
    def __init__(self, app: FastAPI) -> None:
        self.app = app

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "http" and scope["method"] == "POST":
            parts = scope["path"].split("/")
            # "", "v1", "services", ns, name, version, method
            if (len(parts) == 7 and parts[1] == "v1" and parts[2] == "services"
                    and all(parts[3:])):
                await self._call(scope, receive, send, parts[3:])
                return
        await self.app(scope, receive, send)

    async def _call(self, scope: dict[str, Any], receive: Any, send: Any,
                    target: list[str]) -> None:
        scope.setdefault("app", self.app)
        request = Request(scope, receive)
        try:
            response = await calls.handle_call(self.app.state.brass, request, *target)
        except BrassError as exc:
            response = error_response(exc, request)
        except Exception as exc:
            error_id = secrets.token_hex(6)
            log.error("unhandled error %s on %s", error_id, scope["path"], exc_info=exc,
                      extra={"error_id": error_id})
            response = error_response(InternalError(
                f"internal error (error id {error_id}; details are in the gateway log)",
                error_id=error_id), request)
        await response(scope, receive, send)


def create_asgi(app: FastAPI) -> GatewayASGI:
    return GatewayASGI(app)
