"""The end-user API: ``brass.connect('brass://ns/name@1.2', data_mapping=...)`` returns a
proxy whose methods are the service's methods, over plain HTTP to a gateway.

The proxy reads the service's manifest once, validates inputs before sending, decodes
outputs into Brass types, and raises the same exception classes the server raised.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ._config import api_token, gateway_url
from ._encoding import Encoding
from ._exceptions import BadRequest, BrassError, DeadlineExceeded, ValidationError, error_from_wire
from ._references import ServiceRef

if TYPE_CHECKING:
    import httpx

    from ._manifest import MethodManifest, ServiceManifest

# httpx, the codecs (numpy), manifests (pydantic) and types are imported where a request
# needs them: a same-host dataset push or pull, which speaks through ``_bulk``, never
# imports them, and every CLI command starts sooner.


def decode(data: Any, encoding: Encoding) -> Any:
    from ._codec import decode as decode_tree

    return decode_tree(data, encoding)


def encode(tree: Any, encoding: Encoding) -> bytes:
    from ._codec import encode as encode_tree

    return encode_tree(tree, encoding)


def parse_type_name(name: str) -> Any:
    from ._types import parse_type_name as parse

    return parse(name)

FINAL_JOB_STATES = ("succeeded", "failed", "cancelled")


class Client:
    """A connection to one gateway (``url``, else ``BRASS_URL``, else the local platform)."""

    def __init__(self, url: str | None = None, token: str | None = None,
                 encoding: str = "binary", timeout_s: float = 60.0,
                 transport: httpx.BaseTransport | None = None) -> None:
        self.url = gateway_url(url)
        self.encoding = Encoding.from_name(encoding)
        self.timeout_s = timeout_s
        self.transport = transport
        self.headers = {"user-agent": "brass-python"}
        token = api_token(token)
        if token:
            self.headers["authorization"] = f"Bearer {token}"
        self._http: httpx.Client | None = None

    @property
    def http(self) -> httpx.Client:
        """The httpx connection, made on first use."""
        if self._http is None:
            import httpx

            # Plain http:// needs no TLS context (loading the CA bundle costs 20 ms).
            self._http = httpx.Client(base_url=self.url, headers=self.headers,
                                      transport=self.transport,
                                      timeout=httpx.Timeout(self.timeout_s + 10, connect=10),
                                      verify=self.url.startswith("https:"))
        return self._http

    def close(self) -> None:
        if self._http is not None:
            self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *_: Any) -> None:
        self.close()

    # -- plumbing
    def _send(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        import httpx

        try:
            response = self.http.request(method, path, **kwargs)
        except httpx.TimeoutException as exc:
            raise DeadlineExceeded(f"{self.url}{path}: no answer in time ({exc})") from None
        except httpx.TransportError as exc:
            raise BrassError(f"cannot reach the Brass gateway at {self.url} ({exc}); is "
                             "'brass up' running, or BRASS_URL set?") from None
        if response.status_code >= 400:
            raise _error_of(response)
        return response

    def get_json(self, path: str) -> Any:
        return self._send("GET", path, headers={"accept": "application/json"}).json()

    def put_json(self, path: str, body: Any) -> Any:
        return self._send("PUT", path, json=body).json()

    # -- services
    def services(self) -> list[dict[str, Any]]:
        return list(self.get_json("/v1/services")["services"])

    def manifest(self, ref: ServiceRef) -> ServiceManifest:
        from ._manifest import ServiceManifest

        data = self.get_json(_service_path(ref))
        return ServiceManifest.model_validate({**data, "runtime": {"kind": "process",
                                                                   "entry": "remote:Service"}})

    def load(self, manifest: ServiceManifest, replicas: int = 1,
             public: bool | None = None) -> dict[str, Any]:
        """Register a service version and start its replicas; ``public=False`` makes the
        service private to its namespace's owners (None leaves its setting as it is)."""
        path = f"/v1/services/{manifest.namespace}/{manifest.name}/{manifest.version}"
        body: dict[str, Any] = {"manifest": manifest.model_dump(mode="json"),
                                "replicas": replicas}
        if public is not None:
            body["public"] = public
        return dict(self.put_json(path, body))

    def load_pipeline(self, spec: Any) -> dict[str, Any]:
        """Register a ``PipelineSpec`` (or its JSON as a dict); it is then called like a
        service."""
        from ._pipeline import PipelineSpec

        spec = spec if isinstance(spec, PipelineSpec) else PipelineSpec.model_validate(spec)
        path = f"/v1/pipelines/{spec.namespace}/{spec.name}/{spec.version}"
        return dict(self.put_json(path, spec.model_dump(mode="json")))

    def call(self, ref: ServiceRef, method: str, inputs: dict[str, Any],
             data_mapping: dict[str, str] | None = None, timeout_s: float | None = None,
             mode: str = "sync") -> httpx.Response:
        """Send already wire-shaped ``inputs``; the raw response."""
        body: dict[str, Any] = {"inputs": inputs}
        if data_mapping:
            body["data_mapping"] = data_mapping
        headers = {"content-type": self.encoding.value, "accept": self.encoding.value,
                   "x-brass-timeout": f"{timeout_s or self.timeout_s:g}"}
        return self._send("POST", f"{_service_path(ref)}/{method}", content=encode(
            body, self.encoding), headers=headers, params={"mode": mode} if mode != "sync"
            else None)

    def job(self, job_id: str) -> dict[str, Any]:
        response = self._send("GET", f"/v1/jobs/{job_id}",
                              headers={"accept": self.encoding.value})
        return dict(decode(response.content, self.encoding))

    def cancel_job(self, job_id: str) -> dict[str, Any]:
        response = self._send("POST", f"/v1/jobs/{job_id}/cancel",
                              headers={"accept": self.encoding.value})
        return dict(decode(response.content, self.encoding))


def _service_path(ref: ServiceRef) -> str:
    return f"/v1/services/{ref.namespace}/{ref.name}/{ref.selector}"


def _error_of(response: httpx.Response) -> BrassError:
    try:
        encoding = Encoding.from_content_type(response.headers.get("content-type"))
        body = decode(response.content, encoding)
    except (BrassError, ValueError):
        return error_from_wire({}, response.status_code)
    return error_from_wire(body if isinstance(body, dict) else {}, response.status_code)


@dataclass
class CallResult:
    """Decoded outputs (by name, in declared order) and the call's metadata (request id,
    worker, dataset versions used)."""

    outputs: dict[str, Any]
    meta: dict[str, Any]

    def values(self) -> Any:
        items = list(self.outputs.values())
        if not items:
            return None
        return items[0] if len(items) == 1 else tuple(items)


class Job:
    """A call running as a job: ``status()``, ``wait()``, ``cancel()``."""

    def __init__(self, method: MethodProxy, job_id: str) -> None:
        self.method = method
        self.id = job_id

    def status(self) -> dict[str, Any]:
        return self.method.service.client.job(self.id)

    def cancel(self) -> dict[str, Any]:
        return self.method.service.client.cancel_job(self.id)

    def wait(self, timeout_s: float | None = None, poll_s: float = 0.2,
             on_progress: Callable[[float, str], None] | None = None) -> CallResult:
        """Block until the job ends; its result, or the exception it ended with."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            view = self.status()
            if on_progress:
                on_progress(float(view.get("progress", 0)), str(view.get("message", "")))
            if view["state"] in FINAL_JOB_STATES:
                return self.method.result_of(view, int(view.get("status") or 500))
            if deadline is not None and time.monotonic() > deadline:
                raise DeadlineExceeded(f"job {self.id} still {view['state']} after "
                                       f"{timeout_s:g} s")
            time.sleep(poll_s)


class MethodProxy:
    def __init__(self, service: ServiceProxy, spec: MethodManifest) -> None:
        self.service = service
        self.spec = spec
        self.__doc__ = f"{spec.signature()}\n\n{spec.doc}"

    def _inputs(self, args: tuple[Any, ...], kwargs: dict[str, Any]) -> dict[str, Any]:
        params = self.spec.inputs
        if len(args) > len(params):
            raise ValidationError(f"{self.spec.name}() takes {len(params)} input(s) "
                                  f"({', '.join(p.name for p in params)}), got {len(args)}")
        values = dict(zip((p.name for p in params), args))
        for name, value in kwargs.items():
            if name in values:
                raise ValidationError(f"{self.spec.name}(): input {name!r} given twice")
            values[name] = value
        wire = {}
        for param in params:
            if param.name not in values:
                raise ValidationError(f"{self.spec.name}(): missing input {param.name!r} "
                                      f"({param.type})")
            kind = parse_type_name(param.type)
            wire[param.name] = kind.to_wire(kind.validate(values.pop(param.name),
                                                          f"input {param.name!r}"))
        if values:
            raise ValidationError(f"{self.spec.name}(): unknown input(s) {sorted(values)}")
        return wire

    def call(self, *args: Any, timeout_s: float | None = None, **kwargs: Any) -> CallResult:
        """Call and return outputs with metadata."""
        service = self.service
        response = service.client.call(service.ref, self.spec.name, self._inputs(args, kwargs),
                                       service.data_mapping, timeout_s)
        tree = decode(response.content, service.client.encoding)
        return self.result_of(tree, response.status_code,
                              response.headers.get("x-brass-version"))

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.call(*args, **kwargs).values()

    def submit(self, *args: Any, **kwargs: Any) -> Job:
        """Start the call as a job (``?mode=job``); returns at once."""
        service = self.service
        response = service.client.call(service.ref, self.spec.name, self._inputs(args, kwargs),
                                       service.data_mapping, mode="job")
        return Job(self, str(decode(response.content, service.client.encoding)["job_id"]))

    def result_of(self, tree: Any, status: int, version: str | None = None) -> CallResult:
        if not isinstance(tree, dict):
            raise BadRequest("the gateway answered with an unreadable body")
        if "error" in tree:
            raise error_from_wire(tree, status)
        spec = self.service.method_spec(self.spec.name, version)
        outputs = tree.get("outputs", {})
        decoded = {p.name: parse_type_name(p.type).from_wire(outputs.get(p.name),
                                                             f"output {p.name!r}")
                   for p in spec.outputs}
        return CallResult(decoded, dict(tree.get("meta", {})))


class ServiceProxy:
    """One service, as seen through a gateway; attributes are its methods."""

    def __init__(self, client: Client, ref: ServiceRef,
                 data_mapping: dict[str, str] | None) -> None:
        self.client = client
        self.ref = ref
        self.data_mapping = dict(data_mapping or {})
        self.manifest = client.manifest(ref)
        self._by_version = {self.manifest.version: self.manifest}
        for spec in self.manifest.methods:
            setattr(self, spec.name, MethodProxy(self, spec))
        unknown = set(self.data_mapping) - {r.name for r in self.manifest.data_resources}
        if unknown:
            raise ValidationError(f"data_mapping names resource(s) {sorted(unknown)} that "
                                  f"{ref.qualified_name} does not declare; it declares "
                                  f"{[r.name for r in self.manifest.data_resources]}")

    def method_spec(self, name: str, version: str | None) -> MethodManifest:
        """The method as declared by the version that answered (``latest`` may move)."""
        manifest = self._by_version.get(version or self.manifest.version)
        if manifest is None:
            manifest = self.client.manifest(ServiceRef(self.ref.namespace, self.ref.name,
                                                       str(version)))
            self._by_version[manifest.version] = manifest
        spec = manifest.method(name)
        if spec is None:
            raise BadRequest(f"{self.ref.qualified_name}@{manifest.version} has no method "
                             f"{name!r}")
        return spec

    def __repr__(self) -> str:
        methods = ", ".join(m.signature() for m in self.manifest.methods)
        return f"<brass service {self.ref.qualified_name}@{self.manifest.version}: {methods}>"


def connect(url: str, data_mapping: dict[str, str] | None = None, encoding: str = "binary",
            gateway: str | None = None, token: str | None = None,
            timeout_s: float = 60.0) -> ServiceProxy:
    """A proxy for the service at ``brass://ns/name[@version]``.

    ``gateway`` (or ``BRASS_URL``, or the running ``brass up``) is where calls go;
    ``encoding`` is ``'binary'`` (msgpack, the default) or ``'verbose'`` (JSON).
    """
    ref = ServiceRef.parse(url)
    return ServiceProxy(Client(gateway, token, encoding, timeout_s), ref, data_mapping)
