"""ROS messages on the wire of a call (issue 11): a robot posts what its drivers publish and
may be answered in ROS messages, with no conversion layer of its own.

Requests, either of:
- ``Content-Type: application/x-ros2-cdr; type=sensor_msgs/msg/PointCloud2[; input=NAME]``
  (ROS 2, CDR as ``rclpy.serialization.serialize_message`` gives it) or
  ``application/x-ros1; type=sensor_msgs/PointCloud2`` (ROS 1 serialisation): the body is
  exactly one message, for the input named by ``input=`` (default: the one input that can be
  read from that message type). Other inputs go in ``X-Brass-Inputs`` (a JSON object in the
  verbose form) and the data mapping in ``X-Brass-Data-Mapping`` (a JSON object).
- an ordinary msgpack or JSON body in which any input value (of a type other than Json) may
  be ``{"ros": {"type": "sensor_msgs/msg/PointCloud2", "format": "cdr"|"ros1", "data": ...}}``
  (``data``: bytes, a uint8 array, or ``{"base64": ...}`` in JSON).

Replies (sync calls), chosen by ``Accept``:
- ``application/x-ros2-cdr`` or ``application/x-ros1`` with ``output=NAME`` (default: the
  only output) and optionally ``type=`` (another ROS form of that output, such as
  ``geometry_msgs/msg/Pose``): the body is exactly that message; the call's meta is in the
  ``X-Brass-Meta`` header (JSON).
- ``application/x-brass-msgpack; ros=cdr`` (or ``ros1``; or ``application/json; ros=...``):
  the usual ``{"outputs", "meta"}`` map in which each output with a ROS form is a ``{"ros":
  ...}`` value. This is also the default reply to a request whose body is a ROS message.
ROS replies carry the header stamp of the request's first ROS message, so a robot can match
results to sensor data. Errors stay Brass errors (JSON for a raw-message ``Accept``).

Everything here is decided from the headers before the method runs, so a reply form that
cannot be produced is refused without calling the service.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from fastapi import Response

from brass._codec import Encoding, decode_binary, decode_verbose, encode, encode_verbose
from brass._exceptions import BadRequest, BrassError, ValidationError
from brass._manifest import MethodManifest

from .state import type_of

ROS_MEDIA_TYPES = {"application/x-ros2-cdr": "cdr", "application/x-ros1": "ros1"}
_MAP_MEDIA_TYPES = {"application/x-brass-msgpack": Encoding.BINARY,
                    "application/msgpack": Encoding.BINARY,
                    "application/x-msgpack": Encoding.BINARY,
                    "application/json": Encoding.VERBOSE}
ROS_PARAMETER = "ros"


def _ros() -> Any:
    """``brass.ros`` (the SDK's ``ros`` extra), imported on the first ROS call."""
    try:
        from brass.ros import _conversions, _messages
    except ImportError:
        raise BadRequest("this gateway was installed without ROS support; install "
                         "'brass[ros]' next to it") from None
    return _conversions, _messages


def media_type(text: str) -> tuple[str, dict[str, str]]:
    """``type/subtype`` (lower case) and its parameters."""
    media, *params = text.split(";")
    parsed = {}
    for param in params:
        key, sep, value = param.partition("=")
        if sep:
            parsed[key.strip().lower()] = value.strip().strip('"')
    return media.strip().lower(), parsed


@dataclass(frozen=True)
class RosBody:
    """A request body that is exactly one serialised message for input ``input``."""

    format: Any  # brass.ros.RosFormat
    type: str
    input: str
    other_inputs: str | None
    data_mapping: str | None


@dataclass(frozen=True)
class RosReply:
    """Outputs in ROS form: one ``output`` as the whole body (``raw``), or every output with a
    ROS form inside the map (encoded as ``encoding``)."""

    format: Any  # brass.ros.RosFormat
    raw: bool
    output: str | None = None
    type: str | None = None
    encoding: Encoding = Encoding.BINARY


@dataclass
class RosCall:
    """The ROS parts of one call: a message body, a ROS reply, and what was converted."""

    body: RosBody | None = None
    reply: RosReply | None = None
    stamp_ns: int | None = None
    converted: bool = False

    @classmethod
    def negotiate(cls, headers: Mapping[str, str], spec: MethodManifest) -> RosCall:
        """The ROS forms that ``Content-Type`` and ``Accept`` ask for (none for most calls:
        then nothing is imported or checked)."""
        content_type = headers.get("content-type", "")
        accept = headers.get("accept", "")
        if "x-ros" not in content_type and "ros" not in accept:
            return cls()
        call = cls()
        media, params = media_type(content_type)
        if media in ROS_MEDIA_TYPES:
            call.body = _body_form(media, params, headers, spec)
        call.reply = _reply_form(accept, spec)
        if call.reply is None and call.body is not None and not _names_plain_map(accept):
            call.reply = RosReply(call.body.format, raw=False)
        return call

    @property
    def sent(self) -> Encoding | None:
        """The encoding the body counts as: a message body becomes a binary tree here."""
        return Encoding.BINARY if self.body is not None else None

    def parse(self, body: bytes) -> dict[str, Any]:
        """The request tree of a message body: the message for its input, plus the inputs
        and data mapping of the ``X-Brass-*`` headers."""
        assert self.body is not None
        form = self.body
        inputs = _json_header(form.other_inputs, "X-Brass-Inputs")
        if form.input in inputs:
            raise BadRequest(f"X-Brass-Inputs gives input {form.input!r}, which the body "
                             "already is")
        inputs[form.input] = {"ros": {"type": form.type, "format": form.format.value,
                                      "data": body}}
        tree: dict[str, Any] = {"inputs": inputs}
        if form.data_mapping is not None:
            tree["data_mapping"] = _json_header(form.data_mapping, "X-Brass-Data-Mapping")
        return tree

    def unwrap(self, inputs: Any, spec: MethodManifest) -> Any:
        """``inputs`` with every ``{"ros": ...}`` value replaced by the Brass wire tree of the
        declared type; other values are left as they are."""
        if not isinstance(inputs, dict) or not any(
                isinstance(v, dict) and "ros" in v for v in inputs.values()):
            return inputs
        declared = {p.name: p.type for p in spec.inputs}
        out = dict(inputs)
        for name, value in inputs.items():
            kind = declared.get(name)
            if kind is None or kind == "Json" or not (isinstance(value, dict) and "ros" in value):
                continue
            conversions, messages = _ros()
            where = f"input {name!r}"
            message = messages.RosMessage.from_wire(value, where)
            brass_value, stamp = conversions.brass_from_ros(message, kind, where)
            out[name] = type_of(kind).to_wire(brass_value)
            if self.stamp_ns is None and stamp is not None:
                self.stamp_ns = stamp
            self.converted = True
        return out

    def respond(self, response: Response, spec: MethodManifest) -> Response:
        """The reply in ROS form, from the binary reply ``response`` of the call."""
        assert self.reply is not None
        reply = self.reply
        tree = decode_binary(bytes(response.body))
        headers = {k: v for k, v in response.headers.items()
                   if k not in ("content-length", "content-type")}
        if response.status_code >= 400 or not isinstance(tree, dict) or "outputs" not in tree:
            encoding = Encoding.VERBOSE if reply.raw else reply.encoding
            return Response(encode(tree, encoding), status_code=response.status_code,
                            media_type=encoding.value, headers=headers)
        outputs = dict(tree["outputs"])
        types = {p.name: p.type for p in spec.outputs}
        if reply.raw:
            assert reply.output is not None
            message = self._message(outputs[reply.output], types[reply.output], reply.output,
                                    reply.type)
            headers["x-brass-meta"] = encode_verbose(tree.get("meta", {})).decode()
            media = (f"{_media_of(reply.format)}; type={message.type}; "
                     f"output={reply.output}")
            return Response(message.data, status_code=response.status_code, media_type=media,
                            headers=headers)
        conversions, _ = _ros()
        for name, kind in types.items():
            if kind in conversions.CONVERSIONS and name in outputs:
                outputs[name] = self._message(outputs[name], kind, name, None).to_wire()
        body = encode({**tree, "outputs": outputs}, reply.encoding)
        return Response(body, status_code=response.status_code,
                        media_type=f"{reply.encoding.value}; {ROS_PARAMETER}="
                                   f"{reply.format.value}", headers=headers)

    def _message(self, wire: Any, kind: str, name: str, ros_type: str | None) -> Any:
        conversions, _ = _ros()
        assert self.reply is not None
        where = f"output {name!r}"
        try:
            value = type_of(kind).from_wire(wire, where)
        except ValidationError as exc:  # the worker checked it: this would be a bug there
            raise BrassError(f"{where}: the service's reply is not a {kind}: "
                             f"{exc.message}") from None
        return conversions.ros_from_brass(value, kind, self.reply.format, ros_type=ros_type,
                                          stamp_ns=self.stamp_ns or 0, where=where)


def _media_of(fmt: Any) -> str:
    return next(m for m, f in ROS_MEDIA_TYPES.items() if f == fmt.value)


def _body_form(media: str, params: dict[str, str], headers: Mapping[str, str],
               spec: MethodManifest) -> RosBody:
    conversions, messages = _ros()
    fmt = messages.RosFormat.parse(ROS_MEDIA_TYPES[media], "Content-Type")
    if "type" not in params:
        raise BadRequest(f"Content-Type {media}: name the message type, e.g. '{media}; "
                         "type=sensor_msgs/msg/PointCloud2'")
    ros_type = messages.normalize_type(params["type"], "Content-Type type")
    declared = {p.name: p.type for p in spec.inputs}
    name = params.get("input")
    if name is None:
        fits = [n for n, kind in declared.items() if kind in conversions.CONVERSIONS
                and ros_type in conversions.CONVERSIONS[kind].readers]
        if len(fits) != 1:
            raise BadRequest(f"Content-Type: {len(fits)} input(s) of method {spec.name!r} can "
                             f"be read from {ros_type} ({fits}); name one with "
                             f"'; input=NAME' (inputs: {list(declared)})")
        name = fits[0]
    if name not in declared:
        raise ValidationError(f"Content-Type input={name!r}: method {spec.name!r} takes "
                              f"{list(declared)}")
    conversions.reader_for(declared[name], ros_type, f"input {name!r}")
    return RosBody(fmt, ros_type, name, headers.get("x-brass-inputs"),
                   headers.get("x-brass-data-mapping"))


def _reply_form(accept: str, spec: MethodManifest) -> RosReply | None:
    """The first media range of ``Accept`` that Brass speaks decides the reply."""
    for item in accept.split(","):
        media, params = media_type(item)
        if media in ROS_MEDIA_TYPES:
            return _raw_reply(media, params, spec)
        if media in _MAP_MEDIA_TYPES:
            if ROS_PARAMETER not in params:
                return None
            _, messages = _ros()
            fmt = messages.RosFormat.parse(params[ROS_PARAMETER], f"Accept {ROS_PARAMETER}=")
            return RosReply(fmt, raw=False, encoding=_MAP_MEDIA_TYPES[media])
    return None


def _raw_reply(media: str, params: dict[str, str], spec: MethodManifest) -> RosReply:
    conversions, messages = _ros()
    fmt = messages.RosFormat.parse(ROS_MEDIA_TYPES[media], "Accept")
    names = [p.name for p in spec.outputs]
    name = params.get("output")
    if name is None:
        if len(names) != 1:
            raise BadRequest(f"Accept {media}: method {spec.name!r} has outputs {names}; name "
                             f"the one to send with '; output=NAME', or ask for "
                             f"'application/x-brass-msgpack; ros={fmt.value}' to get all")
        name = names[0]
    if name not in names:
        raise BadRequest(f"Accept output={name!r}: method {spec.name!r} has outputs {names}")
    kind = next(p.type for p in spec.outputs if p.name == name)
    ros_type = params.get("type")
    if ros_type is not None:
        ros_type = messages.normalize_type(ros_type, "Accept type")
    conversions.writer_for(kind, ros_type, f"output {name!r}")
    return RosReply(fmt, raw=True, output=name, type=ros_type)


def _names_plain_map(accept: str) -> bool:
    """``Accept`` asks for a Brass map without ROS values (then a message body is answered
    in plain Brass form)."""
    return any(media_type(item)[0] in _MAP_MEDIA_TYPES for item in accept.split(","))


def _json_header(value: str | None, name: str) -> dict[str, Any]:
    if value is None:
        return {}
    tree = decode_verbose(value.encode())
    if not isinstance(tree, dict):
        raise BadRequest(f"{name}: expected a JSON object, got {type(tree).__name__}")
    return tree
