"""Every Redis key and stream field Brass uses, in one place (the broker's wire contract).

A service version ``ns/name@1.2.3`` has one request stream with one consumer group; each
gateway process has its own reply stream; jobs, results and liveness have their own keys.
The keys a service version's workers may touch (``brass_registry.acl``) are those named by
its own name, and those named by random ids it is given (payloads, jobs, reply streams).
"""

from __future__ import annotations

PREFIX = "brass:"
GROUP = "workers"

# registry
SERVICES = PREFIX + "services"                      # set of "ns/name"
REGISTRY_EVENTS = PREFIX + "registry:events"        # pub/sub channel: "ns/name@version"
DESIRED_REPLICAS = PREFIX + "replicas:desired"      # hash "ns/name@version" -> count
TOKENS = PREFIX + "tokens"                          # hash sha256(token) -> identity JSON
PRIVATE_SERVICES = PREFIX + "services:private"      # set of "ns/name" only owners may see
CALL_SECRET = PREFIX + "secret:calls"               # gateways' key for call credentials
WORKER_UIDS = PREFIX + "worker-uids"                # hash "ns/name@version" -> local uid


def owners(namespace: str) -> str:
    """Set of the identity names that own ``namespace`` (its services and datasets)."""
    return f"{PREFIX}namespace:{namespace}:owners"


def versions(qualified_name: str) -> str:
    """Hash version -> manifest JSON of one service."""
    return f"{PREFIX}service:{qualified_name}:versions"


def stream(service_version: str) -> str:
    """Request stream of ``ns/name@1.2.3``."""
    return f"{PREFIX}stream:{service_version}"


def workers(service_version: str) -> str:
    """Sorted set worker id -> last heartbeat (ms) of ``ns/name@1.2.3``."""
    return f"{PREFIX}workers:{service_version}"


def replies(gateway_id: str) -> str:
    return f"{PREFIX}replies:{gateway_id}"


def done(service_version: str, request_id: str) -> str:
    """Set once, atomically with the reply: makes redelivered requests idempotent. Under
    the service version, so its workers' Redis user reaches no other service's markers."""
    return f"{PREFIX}done:{service_version}:{request_id}"


def checkpointed(service_version: str, request_id: str, resource: str) -> str:
    """The dataset version of a request's writable resource's last checkpoint (kept an hour
    after it), where the request goes on from if it runs again."""
    return f"{PREFIX}checkpointed:{service_version}:{request_id}:{resource}"


def committed(service_version: str, request_id: str, resource: str) -> str:
    """The dataset version a request's writable resource committed (kept as long as the
    ``done`` marker), so a redelivered request does not commit its changes twice."""
    return f"{PREFIX}committed:{service_version}:{request_id}:{resource}"


def job(job_id: str) -> str:
    return f"{PREFIX}job:{job_id}"


def cancel(request_id: str) -> str:
    return f"{PREFIX}cancel:{request_id}"


def payload(payload_id: str) -> str:
    return f"{PREFIX}payload:{payload_id}"


# fields of a request entry
F_ID = "id"
F_METHOD = "method"
F_REPLY_TO = "reply_to"
F_DEADLINE = "deadline_ms"
F_BODY = "body"
F_BODY_REF = "body_ref"
F_MAPPING = "mapping"
F_IDENTITY = "identity"
F_JOB = "job"
F_CHAIN = "chain"  # JSON list of the services a service-to-service call came through
F_KEEP_REPLY = "keep_reply"  # a pipeline step: the reply stays in the payload store
F_MAY_REPEAT = "may_repeat"  # the client chose the id: it may send the same request again
F_CALL_AS = "call_as"  # the credential a worker's own calls (self.call) go to the gateway with
F_BODY_KEPT = "body_kept"  # "1": the gateway keeps the body's payload file; leave it
F_REPLY_INTO = "reply_into"  # a kept payload file to write a large reply over
F_REPLY_SOCKET = "reply_socket"  # the gateway's socket in the payload folder (_direct)
# fields of a reply entry (besides F_ID, F_BODY, F_BODY_REF)
F_STATUS = "status"

DONE_TTL_S = 3600
JOB_TTL_S = 24 * 3600
REPLY_STREAM_MAXLEN = 10_000
