"""Running one method of a service instance on a decoded wire tree: inputs checked against
the declaration, outputs checked and turned back into a wire tree.

Shared by the worker runtime and by in-process tests; it knows nothing about Redis.
"""

from __future__ import annotations

from typing import Any

from ._exceptions import InternalError, ValidationError
from ._service import MethodSpec


def read_inputs(spec: MethodSpec, inputs: Any) -> dict[str, Any]:
    """The declared inputs of ``spec`` from the wire tree ``inputs`` (a map by name)."""
    if not isinstance(inputs, dict):
        raise ValidationError(f"method {spec.name!r}: 'inputs' must be an object mapping input"
                              f" names to values, got {type(inputs).__name__}")
    declared = {p.name for p in spec.inputs}
    unknown = sorted(set(inputs) - declared)
    if unknown:
        raise ValidationError(f"method {spec.name!r}: unknown input(s) {unknown}; it takes "
                              f"{[p.name for p in spec.inputs]}")
    missing = [p.name for p in spec.inputs if p.name not in inputs]
    if missing:
        raise ValidationError(f"method {spec.name!r}: missing input(s) {missing}; it takes "
                              + ", ".join(f"{p.name}: {p.type.type_name}" for p in spec.inputs))
    return {p.name: p.type.from_wire(inputs[p.name], f"input {p.name!r}") for p in spec.inputs}


def write_outputs(spec: MethodSpec, result: Any) -> dict[str, Any]:
    """The wire tree of what a method returned: one value for one output, a tuple (or a map
    by name) for several, None for none."""
    values = _as_output_values(spec, result)
    tree = {}
    for param, value in zip(spec.outputs, values):
        try:
            checked = param.type.validate(value, f"output {param.name!r}")
        except ValidationError as exc:
            raise InternalError(f"method {spec.name!r} returned an invalid output: "
                                f"{exc.message}") from exc
        tree[param.name] = param.type.to_wire(checked)
    return tree


def _as_output_values(spec: MethodSpec, result: Any) -> list[Any]:
    names = [p.name for p in spec.outputs]
    if not names:
        if result is not None:
            raise InternalError(f"method {spec.name!r} declares no output but returned "
                                f"{type(result).__name__}")
        return []
    if isinstance(result, dict) and set(result) == set(names) and len(names) > 1:
        return [result[n] for n in names]
    if len(names) == 1:
        return [result]
    if not isinstance(result, (tuple, list)) or len(result) != len(names):
        raise InternalError(f"method {spec.name!r} must return {len(names)} values "
                            f"({', '.join(names)}), got {type(result).__name__}")
    return list(result)
