"""The implementer API (contract 2 of DESIGN.md): decorators that only record, the
manifest they build, and statelessness of service instances."""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
import pytest

import brass
from brass import (
    Int,
    PointCloud,
    Pose,
    Service,
    ServiceManifest,
    String,
    build_manifest,
    data_resource,
    input,
    output,
    startup,
)
from brass._context import CallContext
from brass._invoke import read_inputs, write_outputs
from brass._manifest import ResourceType, Runtime, RuntimeKind
from brass._service import MethodSpec, method_specs, startup_methods

EXAMPLE_DIR = Path(__file__).resolve().parents[3] / "examples" / "instance_recognition"

STARTUP_CALLS: list[str] = []


@data_resource("candidates", doc="objects to look for")
@data_resource("outcomes", writable=True)
@data_resource("models", type="binary")
class Recognizer(Service):
    """Finds objects."""

    version = "1.2.3"

    @startup
    def load(self) -> None:
        STARTUP_CALLS.append("load")

    @input(PointCloud, "cloud", doc="the scene")
    @input(Int, "max_objects")
    @input("String[...]", "only")
    @output(Pose[...], "poses")
    @output(String[...], "labels")
    def detect(self, **inputs: Any) -> Any:
        """Detect objects in a cloud."""
        return [Pose()], ["banana"]

    @output(Int, "count")
    def count(self) -> int:
        return 3


class Stateful(Service):
    @input(Int, "x")
    @output(Int, "y")
    def remember(self, x: int) -> int:
        self.last = x
        return x

    @output(Int, "y")
    def forget(self) -> int:
        del self.cache
        return 0


# ---------------------------------------------------------------- order and types


def test_inputs_and_outputs_keep_source_order_and_canonical_types() -> None:
    manifest = build_manifest(Recognizer, "brass", "recognizer")

    detect = manifest.methods[0]
    assert detect.name == "detect"
    assert [(p.name, p.type) for p in detect.inputs] == [
        ("cloud", "PointCloud"), ("max_objects", "Int"), ("only", "String[...]")]
    assert [(p.name, p.type) for p in detect.outputs] == [
        ("poses", "Pose[...]"), ("labels", "String[...]")]
    assert detect.inputs[0].doc == "the scene"
    assert detect.doc == "Detect objects in a cloud."
    assert detect.signature() == ("detect(cloud: PointCloud, max_objects: Int, only: String[...])"
                                  " -> (poses: Pose[...], labels: String[...])")


def test_methods_keep_definition_order() -> None:
    manifest = build_manifest(Recognizer, "brass", "recognizer")

    assert [m.name for m in manifest.methods] == ["detect", "count"]
    assert manifest.method("count").inputs == []
    assert [(p.name, p.type) for p in manifest.method("count").outputs] == [("count", "Int")]
    assert manifest.method("load") is None


def test_subclass_methods_follow_base_methods() -> None:
    class Extended(Recognizer):
        @output(Int, "n")
        def extra(self) -> int:
            return 1

    assert [m.name for m in build_manifest(Extended, "a", "b").methods] == [
        "detect", "count", "extra"]


def test_decorators_return_the_same_object() -> None:
    def method(self: Any) -> None: ...

    def warm(self: Any) -> None: ...

    class Bare(Service):
        pass

    assert input(Int, "x")(method) is method
    assert output(Int, "y")(method) is method
    assert startup(warm) is warm
    assert data_resource("r")(Bare) is Bare
    assert Recognizer.__dict__["detect"].__name__ == "detect"


def test_startup_runs_neither_at_class_creation_nor_in_build_manifest() -> None:
    calls: list[str] = []

    class Lazy(Service):
        @startup
        def warm(self) -> None:
            calls.append("warm")

        @output(Int, "y")
        def f(self) -> int:
            return 1

    build_manifest(Lazy, "a", "b")
    build_manifest(Recognizer, "a", "b")

    assert calls == []
    assert STARTUP_CALLS == []
    assert startup_methods(Lazy) == ["warm"]


def test_data_resources_keep_source_order() -> None:
    manifest = build_manifest(Recognizer, "brass", "recognizer")

    assert [(r.name, r.type, r.writable) for r in manifest.data_resources] == [
        ("candidates", ResourceType.BINARY, False), ("outcomes", ResourceType.BINARY, True),
        ("models", ResourceType.BINARY, False)]
    assert manifest.resource("candidates").doc == "objects to look for"
    assert manifest.resource("nope") is None


def test_manifest_fields() -> None:
    manifest = build_manifest(Recognizer, "brass", "recognizer")

    assert manifest.version == "1.2.3"
    assert manifest.doc == "Finds objects."
    assert manifest.qualified_name == "brass/recognizer"
    assert manifest.ref == brass.ServiceRef("brass", "recognizer", "1.2.3")
    assert manifest.runtime == Runtime(kind=RuntimeKind.PROCESS,
                                       entry=f"{__name__}:Recognizer")
    assert manifest.runtime.entry.endswith("test_service:Recognizer")
    assert build_manifest(Recognizer, "a", "b", version="2.0.0").version == "2.0.0"
    assert "runtime" not in manifest.public_view()


def test_manifest_json_round_trip() -> None:
    manifest = build_manifest(Recognizer, "brass", "recognizer")

    again = ServiceManifest.from_json(manifest.to_json())

    assert again == manifest
    assert again.to_json() == manifest.to_json()
    assert [p.name for p in again.methods[0].outputs] == ["poses", "labels"]


def test_docker_runtime_needs_an_image() -> None:
    image = Runtime(kind="docker", image="brass/recognizer:1.2.3")

    assert build_manifest(Recognizer, "a", "b", runtime=image).runtime.image == image.image
    with pytest.raises(pydantic.ValidationError):
        Runtime(kind="docker")
    with pytest.raises(pydantic.ValidationError):
        Runtime(kind="process")


@pytest.mark.parametrize("version", ["1.2", "v1.2.3", "1.2.3.4"])
def test_manifest_rejects_a_non_semver_version(version: str) -> None:
    good = build_manifest(Recognizer, "brass", "recognizer")

    with pytest.raises(pydantic.ValidationError):
        ServiceManifest.model_validate({**good.model_dump(), "version": version})


def test_manifest_rejects_unknown_fields() -> None:
    good = build_manifest(Recognizer, "brass", "recognizer").model_dump(mode="json")

    with pytest.raises(pydantic.ValidationError):
        ServiceManifest.model_validate({**good, "colour": "red"})


# ---------------------------------------------------------------- declaration errors


def declare(decorator: Any, name: str = "detect") -> None:
    def method(self: Any) -> None: ...

    method.__name__ = name
    decorator(method)


@pytest.mark.parametrize(
    ("decorate", "fragments"),
    [
        (lambda: declare(input(int, "x")), ["'detect'", "int"]),
        (lambda: declare(output(np.ndarray, "x")), ["'detect'", "ndarray"]),
        (lambda: declare(input("Quaternion", "x")), ["'detect'", "Quaternion"]),
        (lambda: declare(input("Pose[...][...]", "x")), ["'detect'", "Pose[...][...]"]),
        (lambda: declare(input(Int, "my-name")), ["'detect'", "'my-name'", "identifier"]),
        (lambda: declare(input(Int, "class")), ["'detect'", "'class'"]),
        (lambda: declare(output(Int, "2d")), ["'detect'", "'2d'"]),
        (lambda: declare(input(Int, "progress"), name="progress"), ["'progress'", "reserved"]),
        (lambda: declare(output(Int, "x"), name="call"), ["'call'", "reserved"]),
        (lambda: declare(output(Int, "x"), name="_private"), ["'_private'", "reserved"]),
    ],
)
def test_wrong_declarations_raise_at_decoration_time(decorate: Any,
                                                     fragments: list[str]) -> None:
    with pytest.raises(brass.DeclarationError) as info:
        decorate()

    for fragment in fragments:
        assert fragment in str(info.value), (fragment, str(info.value))


def test_duplicate_input_name_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError, match="'detect'.*'cloud'.*twice"):
        class Twice(Service):
            @input(PointCloud, "cloud")
            @input(PointCloud, "cloud")
            def detect(self, **inputs: Any) -> None: ...


def test_duplicate_output_name_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError, match="'detect'.*'poses'.*twice"):
        class Twice(Service):
            @output(Pose[...], "poses")
            @output(Pose, "poses")
            def detect(self) -> None: ...


def test_decorating_a_non_function_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError):
        input(Int, "x")(Int)
    with pytest.raises(brass.DeclarationError):
        startup(3)


def test_data_resource_with_unknown_type_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError, match="'Typed'.*'models'.*'text'"):
        @data_resource("models", type="text")
        class Typed(Service):
            pass


def test_data_resource_twice_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError, match="'models'.*twice"):
        @data_resource("models")
        @data_resource("models", writable=True)
        class Twice(Service):
            pass


def test_data_resource_with_bad_name_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError, match="'my models'"):
        @data_resource("my models")
        class Named(Service):
            pass


def test_data_resource_on_a_non_service_class_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError, match="Service subclass"):
        @data_resource("models")
        class Plain:
            pass

    with pytest.raises(brass.DeclarationError):
        data_resource("models")(lambda: None)


def test_startup_on_a_served_method_is_a_declaration_error() -> None:
    with pytest.raises(brass.DeclarationError, match="'detect'.*@startup"):
        class Both(Service):
            @startup
            @output(Int, "n")
            def detect(self) -> int:
                return 1


def test_served_method_marked_startup_first_is_a_declaration_error() -> None:
    # The same mistake with the decorators the other way round.
    with pytest.raises(brass.DeclarationError, match="'detect'"):
        class Both(Service):
            @output(Int, "n")
            @startup
            def detect(self) -> int:
                return 1


def test_build_manifest_without_methods_is_a_declaration_error() -> None:
    class Empty(Service):
        @startup
        def warm(self) -> None: ...

    with pytest.raises(brass.DeclarationError, match="'Empty'"):
        build_manifest(Empty, "a", "b")


def test_build_manifest_of_a_non_service_is_a_declaration_error() -> None:
    class Plain:
        @output(Int, "n")
        def f(self) -> int:
            return 1

    with pytest.raises(brass.DeclarationError, match="Service"):
        build_manifest(Plain, "a", "b")


def test_declaration_error_is_not_a_wire_error() -> None:
    assert issubclass(brass.DeclarationError, TypeError)
    assert not issubclass(brass.DeclarationError, brass.BrassError)


# ---------------------------------------------------------------- the source's example


@pytest.fixture()
def example_module(monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.syspath_prepend(str(EXAMPLE_DIR))
    return importlib.import_module("example_service")


def test_example_service_manifest(example_module: Any) -> None:
    manifest = build_manifest(example_module.InstanceRecognition, "example",
                              "instance_recognition")

    assert [m.name for m in manifest.methods] == ["detect_objects"]
    method = manifest.methods[0]
    assert [(p.name, p.type) for p in method.inputs] == [("point_cloud", "PointCloud")]
    assert [(p.name, p.type) for p in method.outputs] == [
        ("poses", "Pose[...]"), ("labels", "String[...]")]
    assert [(r.name, r.type, r.writable) for r in manifest.data_resources] == [
        ("candidate_objects", ResourceType.BINARY, False)]
    assert manifest.runtime.entry == "example_service:InstanceRecognition"
    assert startup_methods(example_module.InstanceRecognition) == ["initialize_detector"]


# ---------------------------------------------------------------- statelessness


def spec_of(cls: type, name: str) -> MethodSpec:
    return next(s for s in method_specs(cls) if s.name == name)


def in_call(instance: Service, method: str, in_startup: bool = False) -> Service:
    object.__setattr__(instance, "_brass_context",
                       CallContext("r1", method, in_startup=in_startup))
    return instance


def test_setting_an_attribute_during_a_call_is_a_statelessness_error() -> None:
    instance = in_call(Stateful(), "m")

    with pytest.raises(brass.StatelessnessError) as info:
        instance.cache = {}

    assert "'m'" in info.value.message and "'cache'" in info.value.message
    assert isinstance(info.value, brass.InternalError)
    assert "cache" not in instance.__dict__


def test_deleting_an_attribute_during_a_call_is_a_statelessness_error() -> None:
    instance = Stateful()
    instance.cache = {}
    in_call(instance, "forget")

    with pytest.raises(brass.StatelessnessError, match="'forget'.*'cache'"):
        instance.forget()

    assert instance.cache == {}


def test_a_served_method_that_sets_self_fails_through_read_inputs() -> None:
    instance = in_call(Stateful(), "remember")
    kwargs = read_inputs(spec_of(Stateful, "remember"), {"x": 4})

    with pytest.raises(brass.StatelessnessError, match="'remember'.*'last'"):
        instance.remember(**kwargs)

    assert not hasattr(instance, "last")


def test_startup_may_set_attributes() -> None:
    instance = in_call(Stateful(), "warm", in_startup=True)

    instance.cache = {"model": 1}
    del instance.cache
    instance.cache = {"model": 2}

    assert instance.cache == {"model": 2}


def test_outside_a_call_attributes_may_be_set() -> None:
    instance = Stateful()

    instance.cache = 1

    assert instance.cache == 1
    assert instance.data_resources == {}


# ---------------------------------------------------------------- read_inputs / write_outputs


def test_read_inputs_decodes_declared_inputs() -> None:
    spec = spec_of(Recognizer, "detect")

    kwargs = read_inputs(spec, {"cloud": {"xyz": np.zeros((2, 3), np.float32)},
                                "max_objects": 3, "only": ["banana"]})

    assert list(kwargs) == ["cloud", "max_objects", "only"]
    assert isinstance(kwargs["cloud"], PointCloud) and kwargs["max_objects"] == 3


def test_read_inputs_with_a_missing_input_names_it() -> None:
    spec = spec_of(Recognizer, "detect")

    with pytest.raises(brass.ValidationError) as info:
        read_inputs(spec, {"cloud": {"xyz": np.zeros((2, 3), np.float32)}, "only": []})

    assert "'detect'" in info.value.message and "max_objects" in info.value.message
    assert "missing" in info.value.message


def test_read_inputs_with_an_unknown_input_names_it() -> None:
    spec = spec_of(Stateful, "remember")

    with pytest.raises(brass.ValidationError) as info:
        read_inputs(spec, {"x": 1, "pointcloud": 2})

    assert "'remember'" in info.value.message and "pointcloud" in info.value.message
    assert "unknown" in info.value.message


def test_read_inputs_names_the_input_of_a_wrong_value() -> None:
    with pytest.raises(brass.ValidationError, match="input 'x'.*Int.*str"):
        read_inputs(spec_of(Stateful, "remember"), {"x": "1"})


def test_read_inputs_needs_a_map() -> None:
    with pytest.raises(brass.ValidationError, match="'remember'.*list"):
        read_inputs(spec_of(Stateful, "remember"), [1])


def test_write_outputs_of_several_values() -> None:
    spec = spec_of(Recognizer, "detect")

    by_tuple = write_outputs(spec, ([Pose()], ["banana"]))
    by_name = write_outputs(spec, {"labels": ["banana"], "poses": [Pose()]})

    assert by_tuple == by_name
    assert list(by_tuple) == ["poses", "labels"]
    assert by_tuple["labels"] == ["banana"]
    assert by_tuple["poses"] == [Pose.to_wire(Pose())]


def test_write_outputs_of_one_value() -> None:
    assert write_outputs(spec_of(Recognizer, "count"), 3) == {"count": 3}


@pytest.mark.parametrize("result", [([Pose()],), ([Pose()], ["a"], ["b"]), [Pose()], None,
                                    {"poses": [Pose()]}])
def test_write_outputs_with_a_wrong_number_of_values_is_an_internal_error(result: Any) -> None:
    with pytest.raises(brass.InternalError, match="'detect'.*2 values"):
        write_outputs(spec_of(Recognizer, "detect"), result)


def test_write_outputs_of_an_invalid_value_is_an_internal_error() -> None:
    with pytest.raises(brass.InternalError, match="'detect'.*output 'labels'"):
        write_outputs(spec_of(Recognizer, "detect"), ([Pose()], [3]))


def test_write_outputs_without_declared_outputs() -> None:
    class Quiet(Service):
        @input(Int, "x")
        def poke(self, x: int) -> None: ...

    spec = spec_of(Quiet, "poke")

    assert write_outputs(spec, None) == {}
    with pytest.raises(brass.InternalError, match="'poke'.*no output"):
        write_outputs(spec, 1)
