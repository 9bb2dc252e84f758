"""The headers a call reads: one dict per request, lower-case names, the first of a
repeated name winning (as Starlette's ``Headers.get`` does)."""

from __future__ import annotations

from starlette.requests import Request

from brass._codec import Encoding
from brass_gateway.calls import headers_of, reply_encoding, request_id


def _request(headers: list[tuple[bytes, bytes]]) -> Request:
    return Request({"type": "http", "method": "POST", "path": "/", "query_string": b"",
                    "headers": headers})


def test_headers_are_read_once_into_a_dict_where_the_first_repeat_wins():
    request = _request([(b"accept", b"application/msgpack"), (b"x-request-id", b"abcdefgh1"),
                        (b"x-request-id", b"zzzzzzzz2"), (b"x-brass-note", "caf\u00e9".encode(
                            "latin-1"))])
    headers = headers_of(request)
    assert headers_of(request) is headers
    assert headers == {"accept": "application/msgpack", "x-request-id": "abcdefgh1",
                       "x-brass-note": "caf\u00e9"}
    assert headers["x-request-id"] == request.headers.get("x-request-id")
    assert request_id(request) == ("abcdefgh1", True)
    assert reply_encoding(request, Encoding.VERBOSE) is Encoding.BINARY


def test_a_call_without_the_optional_headers_gets_the_defaults():
    request = _request([])
    assert headers_of(request) == {}
    rid, chosen = request_id(request)
    assert len(rid) == 24 and not chosen
    assert reply_encoding(request, Encoding.VERBOSE) is Encoding.VERBOSE
