"""The baseline of ``bench/gateway.py``: a plain FastAPI echo doing the least comparable work.

``POST /json`` parses the JSON body and returns it re-serialized; ``POST /raw`` returns the
body's bytes as they came (what a binary echo has to do at minimum). The benchmark runs it
with ``uvicorn --loop uvloop --http httptools``, one worker, no access log.
"""

from __future__ import annotations

import json

from fastapi import FastAPI, Request, Response

app = FastAPI()


@app.post("/json")
async def echo_json(request: Request) -> Response:
    tree = json.loads(await request.body())
    return Response(json.dumps(tree, separators=(",", ":")).encode(),
                    media_type="application/json")


@app.post("/raw")
async def echo_raw(request: Request) -> Response:
    return Response(await request.body(),
                    media_type=request.headers.get("content-type", "application/octet-stream"))
