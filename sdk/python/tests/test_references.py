"""Contract 1 of DESIGN.md: the one parser for service and dataset references."""

from __future__ import annotations

import pytest

import brass
from brass import DatasetRef, ServiceRef, Version


def versions(*texts: str) -> list[Version]:
    return [Version.parse(t) for t in texts]


# ---------------------------------------------------------------- ServiceRef.parse


@pytest.mark.parametrize(
    ("text", "namespace", "name", "selector"),
    [
        ("ns/name", "ns", "name", "latest"),
        ("ns/name@1.2.3", "ns", "name", "1.2.3"),
        ("ns/name@1.2", "ns", "name", "1.2"),
        ("ns/name@latest", "ns", "name", "latest"),
        ("brass://ns/name@1", "ns", "name", "1"),
        ("brass://brass/instance_recognition", "brass", "instance_recognition", "latest"),
        ("my-org/point.cloud_filter@0.10.0", "my-org", "point.cloud_filter", "0.10.0"),
    ],
)
def test_service_ref_parses(text: str, namespace: str, name: str, selector: str) -> None:
    ref = ServiceRef.parse(text)

    assert (ref.namespace, ref.name, ref.selector) == (namespace, name, selector)
    assert ref.qualified_name == f"{namespace}/{name}"
    assert str(ref) == f"{namespace}/{name}@{selector}"


def test_service_ref_is_exact_only_for_a_full_version() -> None:
    assert ServiceRef.parse("ns/name@1.2.3").is_exact
    assert not ServiceRef.parse("ns/name@1.2").is_exact
    assert not ServiceRef.parse("ns/name@1").is_exact
    assert not ServiceRef.parse("ns/name").is_exact


def test_service_ref_round_trips_through_str() -> None:
    for text in ("ns/name@1.2.3", "ns/name@1.2", "ns/name@latest"):
        assert ServiceRef.parse(str(ServiceRef.parse(text))) == ServiceRef.parse(text)


@pytest.mark.parametrize(
    "text",
    ["noslash", "ns/name@", "ns/name@1.2.3.4", "ns/na me", "ns/name@1.x", "ns/name@v1",
     "/name", "ns/", "ns/name/extra", "ns/name@01.2", "ns/name@1.2@3", "ns/name/method"],
)
def test_bad_service_refs_raise_bad_request_naming_the_reference(text: str) -> None:
    with pytest.raises(brass.BadRequest) as info:
        ServiceRef.parse(text)

    assert repr(text) in info.value.message
    assert info.value.status == 400


# ---------------------------------------------------------------- resolve


AVAILABLE = versions("1.2.0", "1.2.5", "1.2.10", "1.10.0", "1.3.0", "2.0.0", "0.9.9", "1.9.0")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("ns/name@1.2", "1.2.10"),
        ("ns/name@1", "1.10.0"),
        ("ns/name@latest", "2.0.0"),
        ("ns/name", "2.0.0"),
        ("ns/name@1.2.5", "1.2.5"),
        ("ns/name@0", "0.9.9"),
        ("ns/name@1.3", "1.3.0"),
    ],
)
def test_resolve_picks_the_newest_admitted_version(text: str, expected: str) -> None:
    assert ServiceRef.parse(text).resolve(AVAILABLE) == Version.parse(expected)


def test_resolve_prefix_does_not_match_a_longer_component() -> None:
    # 1.2 must not admit 1.20.x or 1.10.x, and 1 must not admit 10.x or 11.x.
    candidates = versions("1.20.0", "1.10.0", "1.2.1", "10.0.0", "11.0.0")

    assert ServiceRef.parse("ns/name@1.2").resolve(candidates) == Version.parse("1.2.1")
    assert ServiceRef.parse("ns/name@1").resolve(candidates) == Version.parse("1.20.0")


def test_resolve_without_match_is_none() -> None:
    assert ServiceRef.parse("ns/name@3").resolve(AVAILABLE) is None
    assert ServiceRef.parse("ns/name@1.2.4").resolve(AVAILABLE) is None
    assert ServiceRef.parse("ns/name").resolve([]) is None


def test_resolve_does_not_depend_on_input_order() -> None:
    ref = ServiceRef.parse("ns/name@1.2")

    assert ref.resolve(list(reversed(AVAILABLE))) == Version.parse("1.2.10")
    assert ref.resolve(sorted(AVAILABLE)) == Version.parse("1.2.10")


def test_pinned_gives_an_exact_reference() -> None:
    ref = ServiceRef.parse("ns/name@1.2").pinned(Version(1, 2, 7))

    assert ref == ServiceRef("ns", "name", "1.2.7")
    assert ref.is_exact


# ---------------------------------------------------------------- DatasetRef


def test_dataset_ref_with_integer_version() -> None:
    ref = DatasetRef.parse("robots/outcomes@12")

    assert (ref.namespace, ref.name, ref.selector) == ("robots", "outcomes", "12")
    assert ref.version_number == 12
    assert ref.qualified_name == "robots/outcomes"


def test_dataset_ref_with_tag() -> None:
    ref = DatasetRef.parse("robots/outcomes@stable-2024")

    assert ref.selector == "stable-2024"
    assert ref.version_number is None


@pytest.mark.parametrize("text", ["robots/outcomes", "robots/outcomes@latest",
                                  "brass://robots/outcomes"])
def test_dataset_ref_latest(text: str) -> None:
    ref = DatasetRef.parse(text)

    assert ref.selector == "latest"
    assert ref.version_number is None
    assert str(ref) == "robots/outcomes@latest"


@pytest.mark.parametrize("text", ["noslash", "ns/name@", "ns/name@1.2", "ns/name@-tag",
                                  "ns/na me@3", "ns/name@has space"])
def test_bad_dataset_refs_raise_bad_request_naming_the_reference(text: str) -> None:
    with pytest.raises(brass.BadRequest) as info:
        DatasetRef.parse(text)

    assert repr(text) in info.value.message


# ---------------------------------------------------------------- Version


def test_version_orders_numerically_not_lexically() -> None:
    assert Version.parse("1.10.0") > Version.parse("1.9.0")
    assert Version.parse("1.9.0") < Version.parse("1.10.0")
    assert Version.parse("2.0.0") > Version.parse("1.99.99")
    assert Version.parse("1.0.10") > Version.parse("1.0.9")
    assert Version.parse("1.2.3") >= Version.parse("1.2.3")
    assert max(versions("1.9.0", "1.10.0", "1.2.0")) == Version(1, 10, 0)
    assert sorted(versions("1.10.0", "0.1.0", "1.9.0")) == versions("0.1.0", "1.9.0", "1.10.0")


def test_version_parse_and_str() -> None:
    version = Version.parse("3.14.159")

    assert (version.major, version.minor, version.patch) == (3, 14, 159)
    assert str(version) == "3.14.159"
    assert Version.parse("1.2.3") == Version(1, 2, 3)
    assert hash(Version.parse("1.2.3")) == hash(Version(1, 2, 3))


@pytest.mark.parametrize("text", ["1.2", "1", "1.2.3.4", "v1.2.3", "01.2.3", "1.2.x", ""])
def test_bad_versions_raise_bad_request(text: str) -> None:
    with pytest.raises(brass.BadRequest) as info:
        Version.parse(text)

    assert repr(text) in info.value.message
