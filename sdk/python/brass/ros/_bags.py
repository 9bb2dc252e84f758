"""Bag replay: call a service for every message of a recorded topic and write the results to
a new bag, so a service can be tried on recorded data (``brass ros replay``).

A ROS 1 bag (``.bag``) or ROS 2 bag (a directory, SQLite or MCAP) is read with rosbags.
Each message goes to the gateway as it is stored, as a ``{"ros": ...}`` input value, and
the reply comes back in ROS form in the bag's own serialisation (``Accept:
application/x-brass-msgpack; ros=<format>``), so the client never converts a message. At
most ``concurrency`` calls are in flight; results are written in the order of the input, at
the input message's bag time, one topic per output (``<prefix>/<output>``): outputs with a
ROS form as that message (stamped with the input's header stamp by the gateway), String,
Int, Float and Bool as ``std_msgs``, anything else as ``std_msgs/String`` holding its
verbose JSON.
"""

from __future__ import annotations

import sys
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._client import Client
from .._codec import Encoding, decode_binary, encode_binary, encode_verbose
from .._exceptions import BrassError, NotFound, ValidationError
from .._manifest import MethodManifest, Parameter
from .._references import ServiceRef
from .._types import parse_type_name
from ._conversions import CONVERSIONS
from ._messages import RosFormat, RosMessage, build, serialize, typestore

_STD: dict[str, str] = {"String": "std_msgs/msg/String", "Int": "std_msgs/msg/Int64",
                        "Float": "std_msgs/msg/Float64", "Bool": "std_msgs/msg/Bool"}
_JSON_TEXT = "std_msgs/msg/String"
ROS_MEDIA_PARAMETER = "ros"
_ROS2_STORAGE = (".db3", ".mcap")


@dataclass
class ReplayReport:
    """What a replay did: messages read, calls that succeeded and failed (with the first
    errors), and the output bag with its topics and their types."""

    bag: Path
    output: Path
    topic: str
    messages: int = 0
    succeeded: int = 0
    failed: int = 0
    topics: dict[str, str] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)

    def summary(self) -> str:
        lines = [f"{self.messages} message(s) from {self.topic}: {self.succeeded} succeeded, "
                 f"{self.failed} failed; wrote {self.output}"]
        lines += [f"  {topic} ({kind})" for topic, kind in self.topics.items()]
        lines += [f"  error: {e}" for e in self.errors]
        return "\n".join(lines)


@dataclass(frozen=True)
class _Output:
    name: str
    brass_type: str
    topic: str
    ros_type: str

    @property
    def has_ros_form(self) -> bool:
        return self.brass_type in CONVERSIONS


def replay_bag(bag: str | Path, topic: str, service: str, method: str,
               output: str | Path | None = None, *, inputs: dict[str, Any] | None = None,
               input_name: str | None = None, data_mapping: dict[str, str] | None = None,
               prefix: str | None = None, concurrency: int = 4, limit: int | None = None,
               with_input: bool = False, gateway: str | None = None, token: str | None = None,
               timeout_s: float = 60.0, progress: bool = True) -> ReplayReport:
    """Call ``service``'s ``method`` for each message of ``topic`` in ``bag`` and write the
    outputs to ``output`` (default: beside the bag, ``NAME.brass.bag`` or ``NAME.brass``).

    The message feeds ``input_name``, by default the one input whose type the message can be
    read as; ``inputs`` gives the others (verbose JSON values, as for ``brass call``).
    ``with_input`` copies the input messages into the new bag too.
    """
    from rosbags.highlevel import AnyReader

    if concurrency < 1:
        raise ValidationError(f"concurrency: expected at least 1, got {concurrency}")
    source = _bag_path(Path(bag))
    with AnyReader([source]) as reader:
        fmt = RosFormat.CDR if reader.is2 else RosFormat.ROS1
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            raise NotFound(f"bag {source} has no topic {topic!r}; topics: "
                           f"{sorted(reader.topics)}")
        msgtype = connections[0].msgtype
        target = Path(output) if output else _default_output(source, fmt)
        report = ReplayReport(source, target, topic)
        with Client(gateway, token, timeout_s=timeout_s) as client:
            ref = ServiceRef.parse(service)
            spec = _method(client, ref, method)
            fed = _fed_input(spec, msgtype, input_name)
            fixed = _fixed_inputs(spec, fed, inputs or {})
            outputs = _outputs(spec, prefix or f"/brass/{method}", fmt)
            count = sum(c.msgcount for c in connections)
            count = min(count, limit) if limit is not None else count
            messages = ((stamp, raw) for _, stamp, raw in reader.messages(connections))
            with _BagWriter(target, fmt) as writer:
                copy = writer.topic(topic, msgtype) if with_input else None
                channels = {o.name: writer.topic(o.topic, o.ros_type) for o in outputs}
                report.topics = {o.topic: o.ros_type for o in outputs}

                def call(raw: bytes) -> dict[str, Any]:
                    body = {"inputs": {**fixed, fed.name: RosMessage(
                        msgtype, fmt, np.frombuffer(raw, dtype=np.uint8)).to_wire()}}
                    if data_mapping:
                        body["data_mapping"] = data_mapping
                    return _post(client, ref, method, body, fmt, timeout_s)

                for index, stamp, raw, result in _in_order(call, messages, concurrency, limit,
                                                           count, progress):
                    report.messages += 1
                    if copy is not None:
                        writer.write(copy, stamp, raw)
                    if isinstance(result, BrassError):
                        report.failed += 1
                        if len(report.errors) < 5:
                            report.errors.append(f"message {index} (t={stamp} ns): "
                                                 f"{type(result).__name__}: {result.message}")
                        continue
                    report.succeeded += 1
                    for out in outputs:
                        writer.write(channels[out.name], stamp,
                                     _output_bytes(out, result.get(out.name), fmt))
    return report


def _bag_path(path: Path) -> Path:
    if not path.exists():
        raise NotFound(f"bag {path} does not exist")
    # rosbags opens a ROS 2 bag by its directory; accept the storage file inside it too
    return path.parent if path.is_file() and path.suffix in _ROS2_STORAGE else path


def _default_output(source: Path, fmt: RosFormat) -> Path:
    if fmt is RosFormat.ROS1:
        return source.with_name(f"{source.stem}.brass.bag")
    return source.with_name(f"{source.name}.brass")


def _method(client: Client, ref: ServiceRef, method: str) -> MethodManifest:
    manifest = client.manifest(ref)
    spec = manifest.method(method)
    if spec is None:
        raise NotFound(f"{manifest.qualified_name}@{manifest.version} has no method {method!r}"
                       f"; methods: {[m.name for m in manifest.methods]}")
    return spec


def _fed_input(spec: MethodManifest, msgtype: str, input_name: str | None) -> Parameter:
    """The input the topic's messages feed."""
    if input_name is not None:
        found = next((p for p in spec.inputs if p.name == input_name), None)
        if found is None:
            raise ValidationError(f"input {input_name!r}: method {spec.name!r} takes "
                                  f"{[p.name for p in spec.inputs]}")
        conversion = CONVERSIONS.get(found.type)
        if conversion is None or msgtype not in conversion.readers:
            raise ValidationError(f"input {input_name!r} ({found.type}) cannot be read from "
                                  f"{msgtype} messages")
        return found
    fits = [p for p in spec.inputs
            if p.type in CONVERSIONS and msgtype in CONVERSIONS[p.type].readers]
    if len(fits) != 1:
        raise ValidationError(f"method {spec.name!r}: {len(fits)} input(s) can be read from "
                              f"{msgtype} messages ({[p.name for p in fits]}); name one with "
                              "--input-name")
    return fits[0]


def _fixed_inputs(spec: MethodManifest, fed: Parameter,
                  given: dict[str, Any]) -> dict[str, Any]:
    """The other inputs, checked and in wire form."""
    names = [p.name for p in spec.inputs if p.name != fed.name]
    unknown = sorted(set(given) - set(names))
    missing = [n for n in names if n not in given]
    if unknown or missing:
        raise ValidationError(f"method {spec.name!r}: the bag feeds {fed.name!r}; give the "
                              f"other inputs {names} (missing {missing}, unknown {unknown})")
    wire = {}
    for param in spec.inputs:
        if param.name in given:
            kind = parse_type_name(param.type)
            wire[param.name] = kind.to_wire(kind.validate(given[param.name],
                                                          f"input {param.name!r}"))
    return wire


def _outputs(spec: MethodManifest, prefix: str, fmt: RosFormat) -> list[_Output]:
    outputs = []
    for param in spec.outputs:
        conversion = CONVERSIONS.get(param.type)
        ros_type = conversion.default_ros_type if conversion else _STD.get(param.type,
                                                                           _JSON_TEXT)
        outputs.append(_Output(param.name, param.type, f"{prefix.rstrip('/')}/{param.name}",
                               ros_type))
    return outputs


def _post(client: Client, ref: ServiceRef, method: str, body: dict[str, Any], fmt: RosFormat,
          timeout_s: float) -> dict[str, Any]:
    path = f"/v1/services/{ref.namespace}/{ref.name}/{ref.selector}/{method}"
    response = client._send("POST", path, content=encode_binary(body), headers={
        "content-type": Encoding.BINARY.value, "x-brass-timeout": f"{timeout_s:g}",
        "accept": f"{Encoding.BINARY.value}; {ROS_MEDIA_PARAMETER}={fmt.value}"})
    tree = decode_binary(response.content)
    return dict(tree["outputs"])


def _in_order(call: Any, messages: Iterator[tuple[int, bytes]], concurrency: int,
              limit: int | None, total: int,
              progress: bool) -> Iterator[tuple[int, int, bytes, Any]]:
    """(index, stamp, raw, outputs or the BrassError) for each message, in input order, with
    at most ``concurrency`` calls in flight."""
    from tqdm import tqdm

    window: deque[tuple[int, int, bytes, Future[dict[str, Any]]]] = deque()
    with ThreadPoolExecutor(max_workers=concurrency) as pool, \
            tqdm(total=total, unit="msg", desc="replay", file=sys.stderr,
                 disable=not progress) as bar:
        for index, (stamp, raw) in enumerate(messages):
            if limit is not None and index >= limit:
                break
            window.append((index, stamp, raw, pool.submit(call, raw)))
            if len(window) >= concurrency:
                yield _settled(window.popleft())
                bar.update()
        while window:
            yield _settled(window.popleft())
            bar.update()


def _settled(entry: tuple[int, int, bytes, Future[dict[str, Any]]]) -> tuple[int, int, bytes,
                                                                               Any]:
    index, stamp, raw, future = entry
    try:
        return index, stamp, raw, future.result()
    except BrassError as exc:
        return index, stamp, raw, exc


def _output_bytes(out: _Output, value: Any, fmt: RosFormat) -> bytes:
    """One output of a reply as a serialised message of ``out.ros_type``."""
    if out.has_ros_form:
        message = RosMessage.from_wire(value, f"output {out.name!r}")
        return bytes(message.data)
    if out.brass_type in _STD:
        return serialize(build(fmt, out.ros_type, data=value), fmt)
    return serialize(build(fmt, _JSON_TEXT, data=encode_verbose(value).decode()), fmt)


class _BagWriter:
    """A new ROS 1 or ROS 2 bag, one connection per topic."""

    def __init__(self, path: Path, fmt: RosFormat) -> None:
        from rosbags.rosbag1 import Writer as Writer1
        from rosbags.rosbag2 import Writer as Writer2

        if path.exists():
            raise ValidationError(f"output {path} exists already; choose another --output")
        self.fmt = fmt
        self.writer: Any = Writer1(path) if fmt is RosFormat.ROS1 else Writer2(
            path, version=Writer2.VERSION_LATEST)

    def __enter__(self) -> _BagWriter:
        self.writer.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.writer.close()

    def topic(self, name: str, ros_type: str) -> Any:
        return self.writer.add_connection(name, ros_type, typestore=typestore(self.fmt))

    def write(self, connection: Any, stamp: int, data: bytes) -> None:
        self.writer.write(connection, stamp, data)
