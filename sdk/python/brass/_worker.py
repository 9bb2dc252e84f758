"""The worker runtime: one process serving one service version from its Redis stream.

Competing consumers in the stream's group share the load. Each entry is handled once: the
reply, the ``done`` marker and the XACK are written by one Lua script, so a request that is
redelivered (its first worker died, another claimed it with XAUTOCLAIM after the visibility
timeout) gets exactly one reply. While a call runs, a heartbeat thread keeps its entry's idle
time low so that only dead workers' entries are claimed.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _keys
from ._answers import done_marker, kept_answer
from ._codec import decode_binary, encode_binary_parts
from ._context import CallContext
from ._direct import DirectReplies, frame
from ._exceptions import (
    BrassError,
    Cancelled,
    DeadlineExceeded,
    InternalError,
    NotFound,
    StatelessnessError,
    ValidationError,
)
from ._instances import InstancePool, load_service_class
from ._invoke import read_inputs, write_outputs
from ._payloads import INLINE_LIMIT, FilePayloadStore, PayloadStore, RedisPayloadStore
from ._peer import CallOrigin, GatewayPeerCaller, PeerCaller
from ._references import ServiceRef
from ._resp import RespClient
from ._service import MethodSpec, method_specs
from ._worker_resources import WorkerResources

log = logging.getLogger("brass.worker")
FAST_CALL_S = 0.002
FLUSH_AFTER_S = 0.001
BROKER_LOST_EXIT_S = 10.0
BLOCK_S = 1.0  # a read waits this long for requests before the loop looks around again

# Answered entries are deleted, so a stream's length is its queue depth (waiting + running).
# KEYS: done, stream, reply stream, job hash; "none" is the stream again (every key named must
# be one the worker's Redis user may touch, and '' is none of them)
# ARGV: group, entry id, done marker (the worker id, or a kept answer: _answers), its ttl, status,
# body, body ref, request id, maxlen, state, updated, replay ("1": a repeated request answered
# again from the marker: the reply is written although the marker is there)
_FINISH = """
if redis.call('SET', KEYS[1], ARGV[3], 'NX', 'EX', ARGV[4]) or ARGV[12] == '1' then
  if KEYS[3] ~= KEYS[2] then
    redis.call('XADD', KEYS[3], 'MAXLEN', '~', ARGV[9], '*', 'id', ARGV[8],
               'status', ARGV[5], 'body', ARGV[6], 'body_ref', ARGV[7])
  end
  if KEYS[4] ~= KEYS[2] then
    redis.call('HSET', KEYS[4], 'state', ARGV[10], 'status', ARGV[5], 'result', ARGV[6],
               'progress',
               ARGV[5] == '200' and '1' or redis.call('HGET', KEYS[4], 'progress') or '0',
               'updated', ARGV[11])
  end
  redis.call('XACK', KEYS[2], ARGV[1], ARGV[2])
  redis.call('XDEL', KEYS[2], ARGV[2])
  return 1
end
redis.call('XACK', KEYS[2], ARGV[1], ARGV[2])
redis.call('XDEL', KEYS[2], ARGV[2])
return 0
"""


@dataclass
class WorkerConfig:
    service: str                      # "ns/name@1.2.3"
    entry: str                        # "pkg.module:Class"
    redis_url: str
    home: Path
    payload_dir: Path | None = None   # None: payloads through Redis
    worker_id: str = field(default_factory=lambda: f"w-{os.getpid()}-{secrets.token_hex(3)}")
    visibility_timeout_s: float = 10.0
    heartbeat_s: float = 1.0
    batch: int = 16
    max_instances: int = 4
    datasets_dir: Path | None = None  # None: <home>/datasets
    cache_dir: Path | None = None     # None: <home>/cache/datasets
    gateway_url: str | None = None    # where self.call goes (None: straight onto the broker)


class Worker:
    def __init__(self, config: WorkerConfig, redis: Any = None) -> None:
        import redis as redis_lib

        self.config = config
        self.redis = redis or redis_lib.Redis.from_url(config.redis_url)
        # the hot loop's round trips (replies written, requests read); redis-py elsewhere
        self.broker = RespClient(config.redis_url, timeout_s=BLOCK_S + 10)
        self.stream = _keys.stream(config.service)
        self.ref = ServiceRef.parse(config.service)
        self.cls = load_service_class(config.entry)
        self.specs: dict[str, MethodSpec] = {s.name: s for s in method_specs(self.cls)}
        self.pool = InstancePool(self.cls, config.max_instances)
        self.payloads: PayloadStore = (FilePayloadStore(config.payload_dir)
                                       if config.payload_dir else RedisPayloadStore(self.redis))
        self.finish_sha = self.redis.script_load(_FINISH)
        self.stopping = threading.Event()
        self.inflight: list[str] = []  # entries read but not yet answered
        # The mapped bodies of answered requests: unmapped only once their replies are
        # written, since unmapping 4.6 MB costs a few tenths of a millisecond here.
        self.answered_bodies: list[Any] = []
        self.call_time_ema_s = 0.0
        self.resources = WorkerResources(config, self.redis)
        self._peers: PeerCaller | GatewayPeerCaller | None = None
        self.direct = DirectReplies(config.payload_dir)

    # -- lifecycle
    def run(self) -> None:
        import redis as redis_lib

        self._ensure_group()
        beat = threading.Thread(target=self._heartbeat, name="heartbeat", daemon=True)
        beat.start()
        log.info("worker %s serving %s", self.config.worker_id, self.config.service)
        last_claim = 0.0
        broker_lost_since: float | None = None
        ready: list[_Finish] = []  # answers not yet written: they go with the next read
        try:
            while not self.stopping.is_set():
                claimed, entries = [], []
                try:
                    if time.monotonic() - last_claim > self.config.visibility_timeout_s / 2:
                        self._flush(ready)
                        ready = []
                        claimed = self._claim_abandoned()
                        last_claim = time.monotonic()
                    entries = self._flush(ready, then_read=True)
                    ready = []
                    broker_lost_since = None
                except (redis_lib.ConnectionError, ConnectionError):
                    broker_lost_since = broker_lost_since or time.monotonic()
                    if time.monotonic() - broker_lost_since > BROKER_LOST_EXIT_S:
                        log.error("broker unreachable for %.0f s; exiting", BROKER_LOST_EXIT_S)
                        return
                    self.stopping.wait(0.5)
                    continue
                if claimed:
                    ready += self.handle_batch(claimed, redelivered=True)
                if entries:
                    ready += self.handle_batch(entries)
        finally:
            with contextlib.suppress(redis_lib.RedisError, ConnectionError):
                self._flush(ready)
                self.redis.zrem(_keys.workers(self.config.service), self.config.worker_id)
            self.direct.close()

    def stop(self, *_: Any) -> None:
        self.stopping.set()

    def _ensure_group(self) -> None:
        """Create the stream's consumer group unless it exists. A worker whose Redis user
        may not (brass_registry.acl) finds it made by the runtime that started it."""
        import redis as redis_lib

        try:
            self.redis.xgroup_create(self.stream, _keys.GROUP, id="0", mkstream=True)
        except redis_lib.exceptions.NoPermissionError:
            pass
        except redis_lib.ResponseError as exc:
            if "BUSYGROUP" not in str(exc):
                raise

    def _heartbeat(self) -> None:
        key = _keys.workers(self.config.service)
        while not self.stopping.is_set():
            try:
                self.redis.zadd(key, {self.config.worker_id: time.time() * 1000})
                inflight = list(self.inflight)
                if inflight:  # keep entries we hold from looking abandoned
                    self.redis.xclaim(self.stream, _keys.GROUP, self.config.worker_id, 0,
                                      inflight, justid=True)  # type: ignore[arg-type]
            except Exception:  # the broker may blink; the next beat retries
                log.warning("heartbeat failed", exc_info=True)
            self.stopping.wait(self.config.heartbeat_s)

    def _read_count(self) -> int:
        # Batches only pay off for quick calls; a slow call holding 15 more requests would
        # starve the other replicas, so slow services read one entry at a time.
        return self.config.batch if self.call_time_ema_s < FAST_CALL_S else 1

    def _claim_abandoned(self) -> list[tuple[bytes, dict[bytes, bytes]]]:
        idle_ms = int(self.config.visibility_timeout_s * 1000)
        result = self.redis.xautoclaim(self.stream, _keys.GROUP, self.config.worker_id,
                                       idle_ms, "0-0", count=self.config.batch)
        claimed = [e for e in result[1] if e[1]]  # deleted entries come back empty
        if claimed:
            log.info("claimed %d abandoned request(s)", len(claimed))
        return claimed

    # -- one request
    def handle_batch(self, entries: list[tuple[bytes, dict[bytes, bytes]]],
                     redelivered: bool = False) -> list[_Finish]:
        """Answer a batch read from the stream. Only requests that may have been answered
        already (redelivered ones, and ids the client chose) are checked first, in one round
        trip; the replies of quick calls are written together: the ready ones are written as
        soon as a call finishes more than FLUSH_AFTER_S after the first of them was ready, so
        a reply waits FLUSH_AFTER_S and at most the one call that ends after that (batches
        are read only while calls are quick, ``_read_count``). Returns the answers not yet
        written."""
        self.inflight += [e[0].decode() for e in entries]
        batch = [(entry_id, {k.decode(): v for k, v in raw.items()}) for entry_id, raw in entries]
        # requests that may have run before: redelivered ones, and ids the client chose
        may_have_run = [redelivered or fields.get(_keys.F_MAY_REPEAT) == b"1"
                        for _, fields in batch]
        suspects = [i for i, suspect in enumerate(may_have_run) if suspect]
        already_done: list[bytes | None] = [None] * len(batch)  # their done markers
        if suspects:
            pipe = self.redis.pipeline(transaction=False)
            for i in suspects:
                pipe.get(_keys.done(self.config.service, batch[i][1][_keys.F_ID].decode()))
            for i, marker in zip(suspects, pipe.execute()):
                already_done[i] = marker
        ready: list[_Finish] = []
        first_ready = 0.0
        for (entry_id, fields), done, resume in zip(batch, already_done, may_have_run):
            if self.stopping.is_set():
                break  # left pending: another worker claims it
            if done is not None:  # answered already
                ready.append(self._answered_already(entry_id, fields, done))
                continue
            if redelivered:  # another worker may answer it too: only the script decides
                fields.pop(_keys.F_REPLY_SOCKET, None)
            started = time.monotonic()
            # a call that may have run before goes on from its checkpoints, if it made any
            ready.append(self._answer(entry_id, fields, resume))
            finished = time.monotonic()
            self.call_time_ema_s += 0.2 * (finished - started - self.call_time_ema_s)
            first_ready = first_ready or finished
            if finished - first_ready > FLUSH_AFTER_S:
                self._flush(ready)
                ready, first_ready = [], 0.0
        return ready

    def handle(self, entry_id: bytes, raw: dict[bytes, bytes]) -> None:
        self._flush(self.handle_batch([(entry_id, raw)]))

    def _answered_already(self, entry_id: bytes, fields: dict[str, bytes],
                          marker: bytes) -> _Finish:
        """A request whose id was answered already. A redelivered duplicate whose id the
        gateway made is only acknowledged: its reply went first. A call whose id the client
        chose (sent again, or a redelivered duplicate: the gateway takes the first reply)
        gets the reply kept in the done marker if it is the same caller's call of the same
        method, else a 409 that says why: either way the method does not run twice."""
        rid = fields[_keys.F_ID].decode()
        if (fields.get(_keys.F_MAY_REPEAT) != b"1" or fields.get(_keys.F_JOB) == b"1"
                or not fields.get(_keys.F_REPLY_TO)):
            return self._prepare_finish(entry_id, rid, {}, "", 0, {})
        status, tree = kept_answer(marker, fields, self.config.service)
        log.info("request %s was answered already: replying %s again", rid, status)
        return self._prepare_finish(entry_id, rid, fields, "", status, tree, replay=True)

    def _answer(self, entry_id: bytes, fields: dict[str, bytes],
                resume: bool = False) -> _Finish:
        rid = fields[_keys.F_ID].decode()
        job_key = _keys.job(rid) if fields.get(_keys.F_JOB) == b"1" else ""
        status, tree = self._execute(rid, fields, job_key, resume)
        return self._prepare_finish(entry_id, rid, fields, job_key, status, tree)

    def _execute(self, rid: str, fields: dict[str, bytes], job_key: str,
                 resume: bool = False) -> tuple[int, dict[str, Any]]:
        started = time.time()
        method = fields[_keys.F_METHOD].decode()
        try:
            deadline = int(fields.get(_keys.F_DEADLINE, b"0"))
            if deadline and time.time() * 1000 > deadline:
                raise DeadlineExceeded(f"call {rid} reached its deadline before a worker was "
                                       "free", started=False)
            if job_key and self.redis.exists(_keys.cancel(rid)):
                raise Cancelled(f"job {rid} was cancelled before it started", started=False)
            if job_key:
                self.redis.hset(job_key, mapping={"state": "running", "worker":
                                                  self.config.worker_id})
            outputs, used = self._run_method(rid, method, fields, job_key, resume)
            meta = {"request_id": rid, "worker": self.config.worker_id,
                    "service": self.config.service, "method": method, "datasets": used,
                    "duration_ms": round((time.time() - started) * 1000, 3)}
            return 200, {"outputs": outputs, "meta": meta}
        except BrassError as exc:
            if exc.status >= 500 and not isinstance(exc, (DeadlineExceeded,
                                                          StatelessnessError)):
                return self._internal(rid, method, exc)
            log.info("request %s %s: %s %s", rid, method, exc.status, exc.message)
            return exc.status, {"error": exc.to_wire()}
        except Exception as exc:
            return self._internal(rid, method, exc)

    def _internal(self, rid: str, method: str, exc: BaseException) -> tuple[int, dict[str, Any]]:
        error_id = secrets.token_hex(6)
        log.error("request %s method %s failed, error id %s\n%s", rid, method, error_id,
                  "".join(traceback.format_exception(exc)))
        err = InternalError(f"method {method!r} of {self.config.service} failed (error id "
                            f"{error_id}; the traceback is in the worker log)",
                            error_id=error_id)
        return 500, {"error": err.to_wire()}

    def _run_method(self, rid: str, method: str, fields: dict[str, bytes], job_key: str,
                    resume: bool = False) -> tuple[dict[str, Any], dict[str, int]]:
        spec = self.specs.get(method)
        if spec is None:
            raise NotFound(f"{self.config.service} has no method {method!r}; methods: "
                           f"{sorted(self.specs)}")
        body = self._body(fields)
        self.answered_bodies.append(body)
        tree = decode_binary(body)
        raw_inputs = tree.get("inputs", {}) if isinstance(tree, dict) else tree
        inputs = read_inputs(spec, self._resolve_references(raw_inputs))
        raw_mapping = fields.get(_keys.F_MAPPING, b"{}") or b"{}"
        mapping = json.loads(raw_mapping) if raw_mapping != b"{}" else {}
        readonly, writable = self.resources.attach(mapping, rid, resume)
        instance = self.pool.get(readonly)
        context = CallContext(rid, method, on_progress=self._progress_reporter(job_key),
                              check_cancelled=(lambda: bool(self.redis.exists(
                                  _keys.cancel(rid)))) if job_key else None,
                              peer_call=self._peer_caller(fields),
                              identity=fields.get(_keys.F_IDENTITY, b"").decode())
        instance.data_resources.clear()
        instance.data_resources.update(readonly)
        instance.data_resources.update(writable)
        object.__setattr__(instance, "_brass_context", context)
        try:
            result = getattr(instance, method)(**inputs)
            outputs = write_outputs(spec, result)
            used = {n: r.version for n, r in {**readonly, **writable}.items()}
            used.update(self.resources.commit(writable, rid))
        except StatelessnessError:
            self.pool.discard(instance)  # its state can no longer be trusted
            raise
        finally:
            object.__setattr__(instance, "_brass_context", None)
            instance.data_resources.clear()
            instance.data_resources.update(readonly)
            for resource in writable.values():
                resource.discard()
        return outputs, used

    def _resolve_references(self, inputs: Any) -> Any:
        """Pipeline inputs given as ``{"$ref": {"payload": id, "output": name}}``: an output
        of an earlier step, read from the payload store where its worker left it, so the
        data moves worker to worker without passing through the gateway."""
        if not isinstance(inputs, dict):
            return inputs
        resolved = dict(inputs)
        for name, value in inputs.items():
            if isinstance(value, dict) and value.keys() == {"$ref"}:
                target = value["$ref"]
                try:
                    tree = decode_binary(self.payloads.get(str(target["payload"])))  # type: ignore[arg-type]
                    resolved[name] = tree["outputs"][target["output"]]
                except (KeyError, TypeError, FileNotFoundError):
                    raise ValidationError(f"input {name!r}: the referenced output {target!r}"
                                          " is gone") from None
        return resolved

    def _peer_caller(self, fields: dict[str, bytes]) -> Any:
        def call(service: str, method: str, args: tuple[Any, ...], kwargs: dict[str, Any],
                 timeout_s: float | None) -> Any:
            origin = CallOrigin(  # made only when the method calls another service
                identity=fields.get(_keys.F_IDENTITY, b"anonymous").decode(),
                deadline_ms=int(fields.get(_keys.F_DEADLINE, b"0") or 0),
                chain=(tuple(json.loads(fields.get(_keys.F_CHAIN) or b"[]"))
                       or (self.config.service,)),
                credential=fields.get(_keys.F_CALL_AS, b"").decode())
            if self._peers is None:
                self._peers = (GatewayPeerCaller(self.config.gateway_url)
                               if self.config.gateway_url else
                               PeerCaller(self.redis, self.config.worker_id, self.payloads))
            return self._peers.call(origin, service, method, args, kwargs, timeout_s)
        return call

    def _body(self, fields: dict[str, bytes]) -> Any:
        ref = fields.get(_keys.F_BODY_REF)
        if ref:
            return self.payloads.get(ref.decode())
        return fields.get(_keys.F_BODY, b"")

    def _progress_reporter(self, job_key: str) -> Any:
        if not job_key:
            return None

        def report(fraction: float, message: str) -> None:
            self.redis.hset(job_key, mapping={"progress": f"{fraction:.4f}", "message": message,
                                              "updated": f"{time.time():.3f}"})
        return report

    # -- data resources
    # -- the reply
    def _prepare_finish(self, entry_id: bytes, rid: str, fields: dict[str, bytes],
                        job_key: str, status: int, tree: dict[str, Any],
                        replay: bool = False) -> _Finish:
        parts = encode_binary_parts(tree)
        reply_to = fields.get(_keys.F_REPLY_TO, b"").decode()
        ref, encoded = "", b""
        keep = fields.get(_keys.F_KEEP_REPLY) == b"1" and status == 200
        if reply_to and (keep or sum(len(p) for p in parts) > INLINE_LIMIT):
            # written as they are (no joined copy), over the file the gateway offers
            ref = self.payloads.put_parts(
                parts, fields.get(_keys.F_REPLY_INTO, b"").decode() or None)
        else:
            encoded = b"".join(parts)
        state = ("succeeded" if status == 200 else "cancelled" if status == 499 else "failed")
        # answered, the body's file is deleted, unless the gateway keeps it for reuse
        body_ref = (fields.get(_keys.F_BODY_REF)
                    if fields.get(_keys.F_BODY_KEPT) != b"1" else None)
        direct = fields.get(_keys.F_REPLY_SOCKET, b"").decode() if reply_to else ""
        marker, ttl = (done_marker(fields, status, tree, b"" if ref else encoded,
                                   self.config.worker_id) if reply_to
                       else (self.config.worker_id, _keys.DONE_TTL_S))
        return _Finish(entry_id, rid,
                       [_keys.done(self.config.service, rid), self.stream,
                        reply_to or self.stream, job_key or self.stream],
                       [_keys.GROUP, entry_id, marker, ttl, status,
                        b"" if ref else encoded, ref, rid, _keys.REPLY_STREAM_MAXLEN, state,
                        f"{time.time():.3f}", "1" if replay else "0"],
                       ref or None, body_ref.decode() if body_ref else None,
                       frame(rid, status, b"" if ref else encoded, ref) if direct else None,
                       direct)

    def _flush(self, ready: list[_Finish],
               then_read: bool = False) -> list[tuple[bytes, dict[bytes, bytes]]]:
        """Write replies, done markers and acknowledgements (one script per request) and,
        with ``then_read``, wait for the next requests: all in one round trip."""
        if not ready and not then_read:
            return []
        self._reply_directly(ready)
        commands: list[tuple[Any, ...]] = [
            ("EVALSHA", self.finish_sha, len(f.keys), *f.keys, *f.args) for f in ready]
        if then_read:
            commands.append(("XREADGROUP", "GROUP", _keys.GROUP, self.config.worker_id,
                             "COUNT", self._read_count(), "BLOCK", int(BLOCK_S * 1000),
                             "STREAMS", self.stream, ">"))
        # one round trip, no redis-py on the way
        results = self.broker.execute(commands, sent=self.answered_bodies.clear)
        read = results.pop() if then_read else None
        if isinstance(read, Exception):
            import redis as redis_lib

            raise redis_lib.ResponseError(str(read))
        if any(_is_noscript(r) for r in results):  # the broker restarted and forgot it
            self.finish_sha = self.redis.script_load(_FINISH)
            self._flush([f for f, r in zip(ready, results) if _is_noscript(r)])
        self._after_flush(ready, results)
        answered = {f.entry_id.decode() for f in ready}
        self.inflight = [e for e in self.inflight if e not in answered]
        # [[stream, [[id, [field, value, ...]], ...]]], or None when the block timed out
        return [(entry_id, dict(zip(flat[::2], flat[1::2])))
                for _, entries in read or [] for entry_id, flat in entries if flat]

    def _reply_directly(self, ready: list[_Finish]) -> None:
        """Write the replies that may go straight to their gateways' sockets (``_direct``);
        their finish scripts then leave the reply stream out."""
        by_socket: dict[str, list[_Finish]] = {}
        for finish in ready:
            if finish.direct_frame is not None and not finish.sent_directly:
                by_socket.setdefault(finish.direct_socket, []).append(finish)
        for name, finishes in by_socket.items():
            if self.direct.send(name, [f.direct_frame for f in finishes]):  # type: ignore[misc]
                for finish in finishes:
                    finish.sent_directly = True
                    finish.keys[2] = self.stream  # the script's "no reply stream"
                    finish.args[5] = b""  # nor a body for it to carry

    def _after_flush(self, ready: list[_Finish], results: list[Any]) -> None:
        for finish, result in zip(ready, results):
            if _is_noscript(result):
                continue
            if isinstance(result, Exception):
                log.error("writing the reply of %s failed: %s", finish.request_id, result)
            if not result and finish.reply_ref and not finish.sent_directly:
                # a duplicate: its reply went first (one sent directly may be in use: the
                # payload sweeper collects it)
                self.payloads.delete(finish.reply_ref)
            if finish.body_ref:
                self.payloads.delete(finish.body_ref)


@dataclass
class _Finish:
    """What answering one request writes: the finish script's keys and arguments."""

    entry_id: bytes
    request_id: str
    keys: list[str]
    args: list[Any]
    reply_ref: str | None
    body_ref: str | None
    direct_frame: bytes | None = None  # the reply for the gateway's socket, if it has one
    direct_socket: str = ""
    sent_directly: bool = False


def _is_noscript(result: Any) -> bool:
    return isinstance(result, Exception) and "NOSCRIPT" in str(result)


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m brass.worker",
                                     description="Serve one Brass service version from its "
                                                 "Redis stream (started by a runtime).")
    parser.add_argument("--service", required=True, help="ns/name@1.2.3")
    parser.add_argument("--entry", required=True, help="package.module:Class")
    parser.add_argument("--redis", default=os.environ.get("BRASS_WORKER_REDIS_URL"),
                        help="Redis URL of the broker (default: $BRASS_WORKER_REDIS_URL, "
                             "which keeps a password out of the process list)")
    parser.add_argument("--home", required=True, help="the Brass home (datasets, caches)")
    parser.add_argument("--datasets-dir", default=None,
                        help="the dataset store (default: <home>/datasets)")
    parser.add_argument("--cache-dir", default=None,
                        help="the dataset cache (default: <home>/cache/datasets)")
    parser.add_argument("--gateway", default=os.environ.get("BRASS_GATEWAY_URL"),
                        help="gateway URL for the service's own calls (self.call); default "
                             "$BRASS_GATEWAY_URL, else they go straight onto the broker")
    parser.add_argument("--payload-dir", default=None,
                        help="shared directory for large payloads (default: through Redis)")
    parser.add_argument("--worker-id", default=None)
    parser.add_argument("--visibility-timeout", type=float, default=float(
        os.environ.get("BRASS_VISIBILITY_TIMEOUT", "10")))
    args = parser.parse_args(argv)
    if not args.redis:
        parser.error("--redis (or BRASS_WORKER_REDIS_URL) is required")
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s %(message)s")
    config = WorkerConfig(service=args.service, entry=args.entry, redis_url=args.redis,
                          home=Path(args.home),
                          payload_dir=Path(args.payload_dir) if args.payload_dir else None,
                          visibility_timeout_s=args.visibility_timeout,
                          datasets_dir=Path(args.datasets_dir) if args.datasets_dir else None,
                          cache_dir=Path(args.cache_dir) if args.cache_dir else None,
                          gateway_url=args.gateway)
    if args.worker_id:
        config.worker_id = args.worker_id
    worker = Worker(config)
    signal.signal(signal.SIGTERM, worker.stop)
    signal.signal(signal.SIGINT, worker.stop)
    worker.run()
    return 0
