"""``/v1/tokens``: create, list and revoke API tokens (admins only). A token is shown once,
when it is created; afterwards only its id (the first hex digits of its SHA-256 digest)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field, field_validator

from .dataset_access import owners_key
from .identity import Action, TokenStore, authorize


class TokenRequest(BaseModel):
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    scopes: list[Action] = Field(default_factory=lambda: [Action.CALL, Action.DATASET_READ])
    owns: list[str] = Field(default_factory=list, description="namespaces it will own")

    @field_validator("owns")
    @classmethod
    def _namespaces(cls, value: list[str]) -> list[str]:
        from brass._references import ServiceRef

        for namespace in value:
            ServiceRef.parse(f"{namespace}/x")  # the namespace rules of every reference
        return value


def tokens_router() -> APIRouter:
    router = APIRouter(tags=["tokens"])

    async def admin(request: Request) -> Any:
        state = request.app.state.brass
        authorize(await state.identify(request.headers.get("authorization")), Action.ADMIN,
                  "tokens")
        return state

    @router.post("/v1/tokens", summary="Create a token (shown once)")
    async def create(body: TokenRequest, request: Request) -> dict[str, Any]:
        state = await admin(request)
        token, token_id = await TokenStore(state.redis).create(
            body.name, {s.value for s in body.scopes})
        for namespace in body.owns:
            await state.redis.sadd(owners_key(namespace), body.name)
        return {"id": token_id, "token": token, "name": body.name,
                "scopes": sorted(s.value for s in body.scopes), "owns": body.owns}

    @router.get("/v1/tokens", summary="List tokens (ids, names, scopes; never the tokens)")
    async def list_tokens(request: Request) -> dict[str, Any]:
        state = await admin(request)
        return {"tokens": await TokenStore(state.redis).list()}

    @router.delete("/v1/tokens/{token_id}", summary="Revoke a token")
    async def revoke(token_id: str, request: Request) -> dict[str, Any]:
        state = await admin(request)
        revoked = await TokenStore(state.redis).revoke(token_id)
        state.tokens._cache.clear()  # this process forgets it at once; others within 5 s
        return {"revoked": revoked}

    return router
