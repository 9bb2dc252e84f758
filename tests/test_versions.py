"""Immutable semver versions: a new version is callable at once, pinned clients are not
affected, and reloading a version with another manifest is a 409."""

from __future__ import annotations

import pytest
from brass_test_services import Echo, Slow

import brass


def _version_of(service):
    return service.echo.call(1).meta["service"].split("@")[1]


def test_new_version_is_callable_at_once_and_pins_hold(platform):
    platform.load(Echo, "test/versioned", version="1.0.0")
    pinned = platform.connect("brass://test/versioned@1.0.0")
    minor = platform.connect("brass://test/versioned@1")
    latest = platform.connect("brass://test/versioned")
    assert _version_of(pinned) == _version_of(minor) == _version_of(latest) == "1.0.0"

    platform.load(Echo, "test/versioned", version="1.1.0")
    assert _version_of(minor) == "1.1.0"  # the next call already sees it
    assert _version_of(pinned) == "1.0.0"

    platform.load(Echo, "test/versioned", version="2.0.0")
    assert _version_of(latest) == "2.0.0"
    assert _version_of(minor) == "1.1.0"
    assert _version_of(platform.connect("brass://test/versioned@1.0")) == "1.0.0"


def test_listing_services_versions_and_signatures(platform):
    platform.load(Echo, "test/listed", version="0.3.0", replicas=0, wait=False)
    with platform.http() as http:
        services = {s["service"]: s["versions"] for s in http.get("/v1/services").json()[
            "services"]}
        versions = http.get("/v1/services/test/listed").json()["versions"]
        manifest = http.get("/v1/services/test/listed/0.3").json()
    assert services["test/listed"] == ["0.3.0"]
    assert [v["version"] for v in versions] == ["0.3.0"]
    echo = next(m for m in manifest["methods"] if m["name"] == "echo_cloud")
    assert [(p["name"], p["type"]) for p in echo["inputs"]] == [("point_cloud", "PointCloud"),
                                                               ("note", "String")]
    assert "runtime" not in manifest  # end-users see the API, not where the code lives


def test_same_version_with_another_manifest_is_409(platform):
    platform.load(Echo, "test/immutable", version="1.0.0", replicas=0, wait=False)
    platform.load(Echo, "test/immutable", version="1.0.0", replicas=0, wait=False)  # same: ok
    manifest = brass.build_manifest(Slow, "test", "immutable", "1.0.0")
    with platform.client() as client, pytest.raises(brass.Conflict, match="immutable"):
        client.load(manifest, replicas=0)


def test_minor_range_calls_the_newest_patch_by_semver_not_by_string_or_load_order(platform):
    # loaded newest first, so neither the last loaded nor the greatest string is the answer
    for version in ("1.3.0", "1.2.10", "1.2.5"):
        platform.load(Echo, "test/semver", version=version)
    assert _version_of(platform.connect("brass://test/semver@1.2")) == "1.2.10"
    assert _version_of(platform.connect("brass://test/semver@1.2.5")) == "1.2.5"
    assert _version_of(platform.connect("brass://test/semver@latest")) == "1.3.0"
    assert _version_of(platform.connect("brass://test/semver")) == "1.3.0"
