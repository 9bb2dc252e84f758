"""The one parser for service and dataset references (contract 1 of DESIGN.md).

Services: ``ns/name``, ``ns/name@1.2.3``, ``ns/name@1.2`` (newest 1.2.x), ``ns/name@latest``,
optionally prefixed ``brass://``. Datasets: ``ns/name``, ``ns/name@<integer>``,
``ns/name@<tag>``, ``ns/name@latest``. A method is never part of a reference.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import total_ordering

from ._exceptions import BadRequest

_SEGMENT = r"[A-Za-z0-9](?:[A-Za-z0-9_.-]{0,62}[A-Za-z0-9])?"
_NAME_RE = re.compile(rf"^(?P<ns>{_SEGMENT})/(?P<name>{_SEGMENT})$")
_SEMVER_RE = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)$")
_SELECTOR_RE = re.compile(r"^(0|[1-9]\d*)(?:\.(0|[1-9]\d*))?(?:\.(0|[1-9]\d*))?$")
_TAG_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,63}$")
LATEST = "latest"
SCHEME = "brass://"


@total_ordering
@dataclass(frozen=True)
class Version:
    """An immutable semantic version ``major.minor.patch`` of a service."""

    major: int
    minor: int
    patch: int

    @classmethod
    def parse(cls, text: str) -> Version:
        match = _SEMVER_RE.match(text)
        if not match:
            raise BadRequest(f"version {text!r}: expected MAJOR.MINOR.PATCH such as 1.0.0")
        return cls(*(int(part) for part in match.groups()))

    def __lt__(self, other: object) -> bool:
        if not isinstance(other, Version):
            return NotImplemented
        return self.as_tuple() < other.as_tuple()

    def as_tuple(self) -> tuple[int, int, int]:
        return (self.major, self.minor, self.patch)

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.patch}"


def _split(text: str, kind: str) -> tuple[str, str, str | None]:
    body = text[len(SCHEME):] if text.startswith(SCHEME) else text
    base, _, selector = body.partition("@")
    match = _NAME_RE.match(base)
    if not match:
        raise BadRequest(
            f"{kind} reference {text!r}: expected 'namespace/name[@version]' with letters, "
            "digits, '_', '-' or '.'")
    if "@" in body and not selector:
        raise BadRequest(f"{kind} reference {text!r}: empty version after '@'")
    return match["ns"], match["name"], selector or None


@dataclass(frozen=True)
class _Reference:
    namespace: str
    name: str
    selector: str = LATEST

    @property
    def qualified_name(self) -> str:
        return f"{self.namespace}/{self.name}"

    def __str__(self) -> str:
        return f"{self.qualified_name}@{self.selector}"


@dataclass(frozen=True)
class ServiceRef(_Reference):
    """``ns/name`` plus a version selector: exact ``1.2.3``, prefix ``1.2`` or ``latest``."""

    @classmethod
    def parse(cls, text: str) -> ServiceRef:
        ns, name, selector = _split(text, "service")
        selector = selector or LATEST
        if selector != LATEST and not _SELECTOR_RE.match(selector):
            raise BadRequest(
                f"service reference {text!r}: version {selector!r} must be 1.2.3, 1.2, 1 "
                "or latest")
        return cls(ns, name, selector)

    @property
    def is_exact(self) -> bool:
        return bool(_SEMVER_RE.match(self.selector))

    def matches(self, version: Version) -> bool:
        """True when ``version`` satisfies this selector."""
        if self.selector == LATEST:
            return True
        wanted = tuple(int(p) for p in self.selector.split("."))
        return version.as_tuple()[: len(wanted)] == wanted

    def resolve(self, versions: list[Version]) -> Version | None:
        """The newest of ``versions`` that this selector admits, or None."""
        admitted = [v for v in versions if self.matches(v)]
        return max(admitted) if admitted else None

    def pinned(self, version: Version) -> ServiceRef:
        return ServiceRef(self.namespace, self.name, str(version))


@dataclass(frozen=True)
class DatasetRef(_Reference):
    """``ns/name`` plus ``latest``, an integer version or a tag."""

    @classmethod
    def parse(cls, text: str) -> DatasetRef:
        ns, name, selector = _split(text, "dataset")
        selector = selector or LATEST
        if not (selector.isdigit() or _TAG_RE.match(selector)):
            raise BadRequest(
                f"dataset reference {text!r}: version {selector!r} must be an integer, a tag "
                "or latest")
        return cls(ns, name, selector)

    @property
    def version_number(self) -> int | None:
        return int(self.selector) if self.selector.isdigit() else None
