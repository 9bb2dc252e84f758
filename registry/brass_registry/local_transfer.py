"""The gateway's transfer socket: dataset push and pull by file descriptor, same host only.

The protocol, and why it is safe, are described in ``brass._local_transfer`` (the client).

A gateway process grants tickets over HTTP, after the usual access checks. Each ticket
says what its connections may do:

- a push ticket lets them store blobs (what ``POST /v1/blobs`` allows), and make a version
  of its dataset from stored blobs (``POST /v1/datasets/{ns}/{name}/versions``, the write
  access checked when the ticket was granted);
- a pull ticket lets them read the blobs of one dataset version.

The sockets are served by a process of their own, ``python -m brass_registry.local_transfer``.
The gateway starts it when it starts, hands it the listening socket, and sends it each
grant over a control socket before answering the HTTP request. The transfer process forks a
child for every connection, and the client opens one connection per thread it transfers
with. So a push hashes on as many cores as the client has threads, and the gateway's own
process (its event loop and its calls) never waits for a transfer's Python.

A push reads each descriptor once, hashing on the way into the store, as an HTTP upload
does. A pull checks each blob against its hash, then copies it with ``copy_file_range``, so
the bytes never reach Python.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import secrets
import selectors
import signal
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import msgpack

from brass._digest import CHUNK, ContentHash
from brass._exceptions import (
    BrassError,
    InternalError,
    NotFound,
    PayloadTooLarge,
    Unauthorized,
    ValidationError,
)
from brass._local_transfer import close_all, receive, send
from brass._references import DatasetRef

from .blobs import BlobStore, blob_store_from_env, check_digest, corrupt, missing_blob
from .datasets import MAX_MESSAGE_CHARS, FileEntry, FilesystemDatasetStore
from .processes import die_with_parent

log = logging.getLogger("brass.transfer")
TICKET_S = 60.0          # a ticket opens connections for this long
MAX_CONNECTIONS = 16     # served at once by one gateway's transfer process
SUN_PATH_MAX = 100       # AF_UNIX paths are at most 107 bytes
MAX_VERSION_BYTES = 256 * 1024 * 1024  # a commit's description (the gateway's body limit)


@dataclass(frozen=True)
class Grant:
    identity: str
    mode: str                 # "push" or "pull"
    dataset: str              # ns/name
    version: int = 0          # pull: the version whose blobs may be read
    blob_limit: int = 0       # push: the largest file that may be stored


class TransferServer:
    """A gateway process's handle on its transfer process (started by ``start``, or else
    by the first grant)."""

    def __init__(self, folder: Path, datasets_root: Path) -> None:
        self.folder = folder
        self.datasets_root = datasets_root
        self.path = ""
        self._lock = threading.Lock()
        self._control: socket.socket | None = None
        self._process: subprocess.Popen[bytes] | None = None
        self._private_dir: str | None = None
        self._closed = False

    def start(self) -> None:
        """Start the transfer process now rather than on the first grant."""
        with self._lock:
            if not self._closed:
                self._running()

    def _running(self) -> None:
        """(Re)start the transfer process unless it runs (the lock held)."""
        if self._process is None or self._process.poll() is not None:
            self._start()

    def grant(self, grant: Grant) -> dict[str, Any]:
        """A ticket for ``grant``, and the socket to present it on. The transfer process
        knows the ticket before this returns."""
        ticket = secrets.token_urlsafe(24)
        with self._lock:
            if self._closed:
                raise NotFound("this gateway is shutting down; its transfer socket is closed")
            self._running()
            assert self._control is not None
            send(self._control, {"ticket": ticket, "expires": time.time() + TICKET_S,
                                 "grant": asdict(grant)})
        return {"socket": self.path, "ticket": ticket, "expires_s": TICKET_S}

    def _start(self) -> None:
        self._stop_process()
        path = self.folder / f"gateway-{os.getpid()}-{secrets.token_hex(3)}.sock"
        if len(str(path)) > SUN_PATH_MAX:  # a deep home: a private folder in /tmp instead
            self._private_dir = tempfile.mkdtemp(prefix="brass-transfer-")
            path = Path(self._private_dir) / "gateway.sock"
        else:  # the folder keeps others out while the socket is made (no umask: threads)
            self.folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        listener.bind(str(path))
        os.chmod(path, 0o600)  # the platform's own user only
        listener.listen(MAX_CONNECTIONS)
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "brass_registry.local_transfer",
                 "--listen-fd", str(listener.fileno()), "--control-fd", str(theirs.fileno()),
                 "--datasets", str(self.datasets_root)],
                pass_fds=(listener.fileno(), theirs.fileno()), preexec_fn=die_with_parent)
        finally:
            listener.close()  # the transfer process holds them now
            theirs.close()
        self._control, self.path = ours, str(path)

    def _stop_process(self) -> None:
        if self._control is not None:
            self._control.close()  # the transfer process ends when its control closes
            self._control = None
        if self._process is not None:
            try:
                self._process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
            self._process = None
        if self.path:
            Path(self.path).unlink(missing_ok=True)
            self.path = ""
        if self._private_dir is not None:
            with contextlib.suppress(OSError):
                os.rmdir(self._private_dir)
            self._private_dir = None

    def close(self) -> None:
        """Stop the transfer process (and with it every connection) and remove the socket."""
        with self._lock:
            self._closed = True
            self._stop_process()


# -- the transfer process

class _Tickets:
    def __init__(self) -> None:
        self.held: dict[str, tuple[float, Grant]] = {}

    def add(self, message: dict[str, Any]) -> None:
        now = time.time()
        for ticket in [t for t, (until, _) in self.held.items() if until < now]:
            del self.held[ticket]
        self.held[str(message["ticket"])] = (float(message["expires"]),
                                             Grant(**message["grant"]))

    def grant_of(self, message: dict[str, Any]) -> Grant:
        held = self.held.get(str(message.get("ticket")))
        if held is None or held[0] < time.time():
            raise Unauthorized("transfer socket: unknown or expired ticket (ask for one with "
                               "POST /v1/datasets/{ns}/{name}/local)")
        return held[1]


def serve(listener: socket.socket, control: socket.socket, datasets_root: Path) -> None:
    """The transfer process: take grants from ``control`` and fork a child for each
    connection on ``listener``, until ``control`` closes (the gateway stopped)."""
    tickets, children = _Tickets(), set[int]()
    selector = selectors.DefaultSelector()
    selector.register(control, selectors.EVENT_READ, "control")
    selector.register(listener, selectors.EVENT_READ, "listener")
    control.setblocking(False)

    def read_grants() -> bool:
        """Every grant waiting on ``control``; False once the gateway has closed it."""
        while True:
            try:
                message, fds = receive(control)
            except BlockingIOError:
                return True
            close_all(fds)
            if message is None:
                return False
            tickets.add(message)

    try:
        while True:
            events = {key.data for key, _ in selector.select(timeout=1.0)}
            # Grants first: one is always sent before its client can connect.
            if "control" in events and not read_grants():
                return
            if "listener" in events:
                read_grants()
                conn, _ = listener.accept()
                if len(children) >= MAX_CONNECTIONS:
                    _refuse(conn, f"{MAX_CONNECTIONS} transfers are running; try again")
                    continue
                pid = os.fork()
                if pid == 0:  # the child serves this connection alone
                    code = 0
                    try:
                        selector.close()
                        listener.close()
                        control.close()
                        signal.signal(signal.SIGTERM, signal.SIG_DFL)
                        die_with_parent()
                        _Connection(conn, tickets, datasets_root).serve()
                    except BaseException:  # the child must never return
                        log.exception("transfer connection failed")
                        code = 1
                    finally:
                        os._exit(code)
                conn.close()
                children.add(pid)
            children -= _reaped(children)
    finally:
        for pid in children:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)


def _reaped(children: set[int]) -> set[int]:
    done = set()
    for pid in children:
        with contextlib.suppress(ChildProcessError):
            if os.waitpid(pid, os.WNOHANG)[0] == pid:
                done.add(pid)
    return done


def _refuse(conn: socket.socket, why: str) -> None:
    with contextlib.suppress(OSError):
        send(conn, {"error": BrassError(why).to_wire()})
    conn.close()


class _Connection:
    """One client connection, served in a child of the transfer process."""

    def __init__(self, conn: socket.socket, tickets: _Tickets, datasets_root: Path) -> None:
        self.conn = conn
        self.tickets = tickets
        self.datasets_root = datasets_root
        self.blobs: BlobStore = blob_store_from_env(datasets_root)
        self.buffer = bytearray(CHUNK)  # files are read through it
        self.grant: Grant | None = None
        self._version_blobs: frozenset[str] | None = None
        self._dataset_store: FilesystemDatasetStore | None = None  # made on first use

    def serve(self) -> None:
        with self.conn:
            while True:
                fds: list[int] = []
                try:
                    message, fds = receive(self.conn)
                    if message is None:
                        return
                    answer = self._answer(message, fds)
                except BrassError as exc:
                    answer = {"error": exc.to_wire()}
                except Exception as exc:  # the connection must answer
                    error_id = secrets.token_hex(4)
                    log.exception("transfer socket: request failed (error id %s)", error_id)
                    answer = {"error": InternalError(
                        f"transfer failed (error id {error_id}): {type(exc).__name__}",
                        error_id=error_id).to_wire()}
                finally:
                    close_all(fds)
                try:
                    send(self.conn, answer)
                except OSError:
                    return  # the client went away

    def _answer(self, message: dict[str, Any], fds: list[int]) -> dict[str, Any]:
        if self.grant is None:
            self.grant = self.tickets.grant_of(message)
            return {"ok": True}
        op, grant = message.get("op"), self.grant
        if op == "put" and grant.mode == "push":
            return {"blobs": [self._store(fd, grant.blob_limit) for fd in fds]}
        if op == "get" and grant.mode == "pull":
            digests = message.get("blobs")
            if not isinstance(digests, list) or len(digests) != len(fds):
                count = len(digests) if isinstance(digests, list) else 0
                raise ValidationError(f"transfer socket: 'get' names {count} blob(s) for "
                                      f"{len(fds)} file descriptor(s); expected one blob per "
                                      "descriptor")
            where = f"{grant.dataset}@{grant.version}"
            allowed = self._blobs_of_version()
            foreign = [d for d in digests if d not in allowed]
            if foreign:
                raise NotFound(f"{len(foreign)} blob(s) are not files of {where}, e.g. "
                               f"{foreign[:3]}")
            return {"sizes": [self._fetch(d, fd, where) for d, fd in zip(digests, fds)]}
        if op == "commit" and grant.mode == "push":
            if len(fds) != 1:
                raise ValidationError(f"transfer socket: 'commit' with {len(fds)} file "
                                      "descriptor(s); expected one, of the version's file")
            return self._commit(fds[0], grant)
        raise ValidationError(f"transfer socket: operation {op!r} with a {grant.mode} "
                              "ticket; expected 'put' or 'commit' (push), or 'get' (pull)")

    def _commit(self, fd: int, grant: Grant) -> dict[str, Any]:
        """The version described by the msgpack in ``fd``, made as the HTTP route makes it."""
        size = _regular_size(fd, "commit")
        if size > MAX_VERSION_BYTES:
            raise PayloadTooLarge(f"commit: a version description of {size} bytes is over "
                                  f"the limit of {MAX_VERSION_BYTES} bytes")
        view, done = memoryview(bytearray(size)), 0
        while done < size and (n := os.preadv(fd, [view[done:]], done)):
            done += n
        files, message, public = _new_version(view[:done])
        made = self._datasets().create_version(grant.dataset, files, message, grant.identity,
                                               public)
        return {"dataset": made.qualified_name, **made.summary()}

    def _datasets(self) -> FilesystemDatasetStore:
        if self._dataset_store is None:
            self._dataset_store = FilesystemDatasetStore(self.datasets_root, self.blobs)
        return self._dataset_store

    def _blobs_of_version(self) -> frozenset[str]:
        if self._version_blobs is None:
            assert self.grant is not None
            version = self._datasets().resolve(
                DatasetRef.parse(f"{self.grant.dataset}@{self.grant.version}"))
            self._version_blobs = frozenset(e.blob for e in version.files.values())
        return self._version_blobs

    def _store(self, fd: int, limit: int) -> list[Any]:
        """Store a regular file's content, read once and hashed on the way: [digest, size,
        whether the store lacked it]."""
        size = _regular_size(fd, "push")
        if size > limit:
            raise PayloadTooLarge(f"push: a file of {size} bytes is over the blob limit of "
                                  f"{limit} bytes")
        fast = getattr(self.blobs, "store_descriptor", None)
        if fast is not None:  # the filesystem store
            return list(fast(fd, limit, self.buffer))
        writer = self.blobs.writer()
        view, offset = memoryview(self.buffer), 0
        try:
            while n := os.preadv(fd, [self.buffer], offset):
                offset += n
                if offset > limit:
                    raise PayloadTooLarge(f"push: a file grew past the blob limit of {limit} "
                                          "bytes while it was read")
                writer.write(view[:n])
        except BaseException:
            writer.abort()
            raise
        digest = writer.digest()
        if self.blobs.sizes([digest]).get(digest) == offset:
            writer.abort()  # stored already (a blob of the wrong size is replaced: repaired)
            return [digest, offset, False]
        writer.commit(digest)
        return [digest, offset, True]

    def _fetch(self, digest: str, fd: int, where: str) -> int:
        """Write a verified blob to the file ``fd`` from its start; its size."""
        _regular_size(fd, "pull")
        check_digest(digest)
        local = self.blobs.local_path(digest)
        if local is None:  # an object store without local files (S3)
            data = self.blobs.read(digest, where)
            _write_all(fd, memoryview(data))
            return len(data)
        try:
            source = os.open(local, os.O_RDONLY | os.O_CLOEXEC)
        except FileNotFoundError:
            raise missing_blob(digest, where) from None
        try:
            # Hashed through the descriptor that is then copied, so what was checked is
            # what the client gets (blob files are the platform's own and read-only).
            # Read into a buffer: as fast as a mapping here, and a file cut short under a
            # mapping would be a SIGBUS.
            hashed, view, size = ContentHash(digest), memoryview(self.buffer), 0
            while n := os.preadv(source, [self.buffer], size):
                hashed.update(view[:n])
                size += n
            if hashed.name() != digest:
                raise corrupt(digest, where)
            return _copy(source, fd, size)
        finally:
            os.close(source)


def _new_version(data: memoryview) -> tuple[dict[str, Any], str, bool | None]:
    """The files, message and public flag of a commit's msgpack, checked as the HTTP
    route's model checks them (paths and digests are checked by ``create_version``)."""
    try:
        body = msgpack.unpackb(data)
    except (ValueError, msgpack.ExtraData) as exc:
        raise ValidationError(f"commit: the version's file is not msgpack ({exc})") from None
    files = body.get("files") if isinstance(body, dict) else None
    if not isinstance(files, dict):
        raise ValidationError("commit: expected a map with 'files': {path: [blob, size]}")
    entries = {}
    for path, entry in files.items():
        if not (isinstance(path, str) and isinstance(entry, list) and len(entry) == 2
                and isinstance(entry[0], str) and type(entry[1]) is int and entry[1] >= 0):
            raise ValidationError(f"commit: file {str(path)[:200]!r}: expected [blob digest, "
                                  f"size >= 0], got {str(entry)[:200]}")
        entries[path] = FileEntry(entry[0], entry[1])
    message, public = body.get("message", ""), body.get("public")
    if not isinstance(message, str) or len(message) > MAX_MESSAGE_CHARS:
        raise ValidationError(f"commit: 'message' must be a string of at most "
                              f"{MAX_MESSAGE_CHARS} characters")
    if public is not None and not isinstance(public, bool):
        raise ValidationError(f"commit: 'public' must be true, false or absent, not {public!r}")
    return entries, message, public


def _regular_size(fd: int, what: str) -> int:
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        raise ValidationError(f"{what}: a file descriptor that is not a regular file "
                              f"({stat.filemode(st.st_mode)}); expected files only")
    return st.st_size


def _copy(source: int, target: int, size: int) -> int:
    """``size`` bytes from the start of ``source`` to the start of ``target``, in the kernel
    when it can (``copy_file_range``), else through a buffer."""
    done = 0
    try:
        while done < size:
            n = os.copy_file_range(source, target, size - done, done, done)
            if n == 0:
                break
            done += n
        return done
    except OSError:
        pass  # another filesystem, or a kernel without it
    buffer = bytearray(CHUNK)
    view = memoryview(buffer)
    while n := os.preadv(source, [buffer], done):
        _write_all(target, view[:n], done)
        done += n
    return done


def _write_all(fd: int, data: memoryview, offset: int = 0) -> None:
    while data:
        n = os.pwrite(fd, data, offset)
        data, offset = data[n:], offset + n


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m brass_registry.local_transfer",
        description="A gateway's same-host transfer process (started by the gateway): "
                    "stores and copies dataset blobs through file descriptors that clients "
                    "pass over a Unix socket.")
    parser.add_argument("--listen-fd", type=int, required=True,
                        help="the listening SOCK_SEQPACKET socket, inherited")
    parser.add_argument("--control-fd", type=int, required=True,
                        help="the socket the gateway sends grants on, inherited")
    parser.add_argument("--datasets", type=Path, required=True,
                        help="the dataset store's root (BRASS_HOME/datasets)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(message)s")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    listener = socket.socket(fileno=args.listen_fd)
    control = socket.socket(fileno=args.control_fd)
    serve(listener, control, args.datasets)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
