"""Large request and response bodies over plain ``http.client`` connections.

Dataset push and pull move their bytes in bodies of up to a few tens of megabytes. httpx
hands such a body through h11 in 64 KiB pieces, copying it several times on the way
(measured here: 24 ms of CPU to receive 16 MB), which is most of a pull's client-side
time; ``http.client`` sends a list of parts with one ``sendall`` each and reads a response
straight into one buffer (5 ms for the same 16 MB). Everything else of the SDK speaks
httpx; this module serves only the transfer's bulk requests, with the same headers,
errors and timeouts as ``Client``.
"""

from __future__ import annotations

import http.client
import json
import threading
from collections.abc import Iterable
from typing import Any
from urllib.parse import urlsplit

from ._encoding import Encoding
from ._exceptions import BrassError, DeadlineExceeded, error_from_wire

Part = bytes | bytearray | memoryview


class BulkResponse:
    def __init__(self, status: int, headers: dict[str, str], body: bytearray) -> None:
        self.status = status
        self.headers = headers
        self.body = body


class BulkConnection:
    """One keep-alive connection per thread to the gateway at ``url``."""

    def __init__(self, url: str, headers: dict[str, str], timeout_s: float) -> None:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise BrassError(f"gateway URL {url!r}: expected http://host[:port]")
        self.url = url
        self.scheme = parts.scheme
        self.host = parts.hostname
        self.port = parts.port
        self.prefix = parts.path.rstrip("/")
        self.headers = dict(headers)
        self.timeout_s = timeout_s
        self._local = threading.local()
        self._all: set[http.client.HTTPConnection] = set()
        self._lock = threading.Lock()

    def _connection(self, fresh: bool = False) -> http.client.HTTPConnection:
        conn: http.client.HTTPConnection | None = getattr(self._local, "conn", None)
        if conn is not None and not fresh:
            return conn
        if conn is not None:
            conn.close()
            with self._lock:
                self._all.discard(conn)
        kind = http.client.HTTPSConnection if self.scheme == "https" else \
            http.client.HTTPConnection
        conn = kind(self.host, self.port, timeout=self.timeout_s)
        self._local.conn = conn
        with self._lock:
            self._all.add(conn)
        return conn

    def request(self, method: str, path: str, parts: Iterable[Part] = (),
                headers: dict[str, str] | None = None) -> BulkResponse:
        """Send ``parts`` as the body (its length declared, nothing joined) and read the
        whole answer into one buffer. A kept-alive connection that the server closed
        meanwhile is reopened once (push and pull requests may be repeated: blobs are
        named by their content). A status of 400 or more raises the error it carries."""
        body = list(parts)
        sent = {**self.headers, **(headers or {}),
                "content-length": str(sum(len(p) for p in body))}
        for attempt in (0, 1):
            conn = self._connection(fresh=attempt == 1)
            try:
                conn.putrequest(method, self.prefix + path, skip_accept_encoding=True)
                for name, value in sent.items():
                    conn.putheader(name, value)
                conn.endheaders()
                for part in body:
                    conn.sock.sendall(part)  # type: ignore[union-attr]
                return self._answer(conn.getresponse(), path)
            except (http.client.RemoteDisconnected, BrokenPipeError,
                    ConnectionResetError) as exc:
                conn.close()
                if attempt == 1:
                    raise BrassError(f"{self.url}{path}: the gateway closed the connection "
                                     f"({exc})") from None
            except TimeoutError:
                conn.close()
                raise DeadlineExceeded(f"{self.url}{path}: no answer in "
                                       f"{self.timeout_s:g} s") from None
            except (OSError, http.client.HTTPException) as exc:
                conn.close()
                raise BrassError(f"cannot reach the Brass gateway at {self.url} ({exc}); is "
                                 "'brass up' running, or BRASS_URL set?") from None
        raise AssertionError("unreachable")

    def _answer(self, response: http.client.HTTPResponse, path: str) -> BulkResponse:
        headers = {k.lower(): v for k, v in response.getheaders()}
        length = headers.get("content-length")
        if length is None:
            body = bytearray(response.read())
        else:
            body = bytearray(int(length))
            view, got = memoryview(body), 0
            while got < len(body):
                n = response.readinto(view[got:])
                if not n:
                    raise BrassError(f"{self.url}{path}: the answer ended after {got} of "
                                     f"{len(body)} bytes")
                got += n
        if response.will_close:
            self._connection(fresh=True)
        if response.status >= 400:
            raise _error(response.status, headers, body)
        return BulkResponse(response.status, headers, body)

    def json(self, method: str, path: str, body: Any = None) -> Any:
        """A JSON request (``body`` None: none) and its decoded JSON answer."""
        parts = [json.dumps(body).encode()] if body is not None else []
        answer = self.request(method, path, parts, {"content-type": "application/json",
                                                    "accept": "application/json"})
        return json.loads(answer.body) if answer.body else None

    def close(self) -> None:
        """Close every thread's connection."""
        with self._lock:
            conns, self._all = self._all, set()
        for conn in conns:
            conn.close()


def _error(status: int, headers: dict[str, str], body: bytearray) -> BrassError:
    from ._codec import decode

    tree: Any = {}
    try:
        tree = decode(bytes(body), Encoding.from_content_type(headers.get("content-type")))
    except (BrassError, ValueError):
        pass
    return error_from_wire(tree if isinstance(tree, dict) else {}, status)


def bulk_connection(client: Any) -> BulkConnection | None:
    """A bulk connection to ``client``'s gateway with its headers, or None when the client
    does not talk over the network (a test transport)."""
    if getattr(client, "transport", None) is not None:
        return None
    headers = {k: v for k, v in client.headers.items()
               if k.lower() in ("authorization", "user-agent")}
    return BulkConnection(client.url, headers, client.timeout_s + 10)

