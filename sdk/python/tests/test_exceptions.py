"""Every error that crosses the wire is rebuilt as the same class (DESIGN.md, "Wire
protocol"), and the package's public names are complete and sorted."""

from __future__ import annotations

import json
import pickle

import pytest

import brass
from brass._exceptions import error_from_wire

WIRE_ERRORS = sorted(
    (getattr(brass, name) for name in brass.__all__
     if isinstance(getattr(brass, name), type) and issubclass(getattr(brass, name),
                                                              brass.BrassError)),
    key=lambda cls: cls.__name__)

STATUSES = {
    brass.BadRequest: 400, brass.Unauthorized: 401, brass.Forbidden: 403, brass.NotFound: 404,
    brass.Conflict: 409, brass.PayloadTooLarge: 413, brass.ValidationError: 422,
    brass.RateLimited: 429, brass.Cancelled: 499, brass.InternalError: 500,
    brass.StatelessnessError: 500, brass.ServiceUnavailable: 503,
    brass.DeadlineExceeded: 504, brass.BrassError: 500,
}


def test_every_wire_error_is_covered() -> None:
    assert set(WIRE_ERRORS) == set(STATUSES)


@pytest.mark.parametrize("cls", WIRE_ERRORS, ids=lambda cls: cls.__name__)
def test_status_codes(cls: type[brass.BrassError]) -> None:
    assert cls.status == STATUSES[cls]
    assert cls("x").to_wire()["status"] == STATUSES[cls]


@pytest.mark.parametrize("cls", WIRE_ERRORS, ids=lambda cls: cls.__name__)
def test_round_trip_through_the_wire(cls: type[brass.BrassError]) -> None:
    error = cls("input 'cloud': expected PointCloud, got Image", retry_after=1.5,
                error_id="e-42", where=["a", 1])
    wire = json.loads(json.dumps({"error": error.to_wire()}))

    for body in (wire, wire["error"]):
        back = error_from_wire(body, status=cls.status)
        assert type(back) is cls
        assert back.message == error.message == str(back)
        assert back.details == {"retry_after": 1.5, "error_id": "e-42", "where": ["a", 1]}


@pytest.mark.parametrize("cls", WIRE_ERRORS, ids=lambda cls: cls.__name__)
def test_the_class_name_wins_over_the_status(cls: type[brass.BrassError]) -> None:
    back = error_from_wire({"error": cls("m").to_wire()}, status=418)

    assert type(back) is cls


@pytest.mark.parametrize("cls", WIRE_ERRORS, ids=lambda cls: cls.__name__)
def test_pickle_round_trip(cls: type[brass.BrassError]) -> None:
    back = pickle.loads(pickle.dumps(cls("boom", error_id="e-1")))

    assert type(back) is cls
    assert back.message == "boom" and back.details == {"error_id": "e-1"}


def test_none_details_are_dropped() -> None:
    error = brass.RateLimited("slow down", retry_after=None, limit=10)

    assert error.details == {"limit": 10}
    assert error.to_wire() == {"type": "RateLimited", "status": 429, "message": "slow down",
                               "details": {"limit": 10}}


@pytest.mark.parametrize(
    ("status", "expected"),
    [(400, brass.BadRequest), (401, brass.Unauthorized), (403, brass.Forbidden),
     (404, brass.NotFound), (409, brass.Conflict), (413, brass.PayloadTooLarge),
     (422, brass.ValidationError), (429, brass.RateLimited), (499, brass.Cancelled),
     (503, brass.ServiceUnavailable), (504, brass.DeadlineExceeded)],
)
def test_unknown_type_names_fall_back_by_status(status: int,
                                                expected: type[brass.BrassError]) -> None:
    back = error_from_wire({"error": {"type": "TeapotError", "message": "short and stout",
                                      "details": {"k": 1}}}, status=status)

    assert type(back) is expected
    assert back.message == "short and stout" and back.details == {"k": 1}


@pytest.mark.parametrize("status", [418, 500, 502])
def test_unknown_type_and_unknown_status_give_a_brass_error(status: int) -> None:
    back = error_from_wire({"type": "Nope", "message": "m"}, status=status)

    assert isinstance(back, brass.BrassError)
    assert back.message == "m"


def test_missing_type_falls_back_by_status() -> None:
    assert type(error_from_wire({"message": "gone"}, status=404)) is brass.NotFound


def test_unreadable_error_bodies_still_give_an_error() -> None:
    for body in ({"error": "oops"}, ["not", "a", "map"], {"error": None}):
        back = error_from_wire(body, status=502)  # type: ignore[arg-type]
        assert isinstance(back, brass.BrassError)
        assert "502" in back.message


def test_missing_message_mentions_the_status() -> None:
    back = error_from_wire({"error": {"type": "NotFound"}}, status=404)

    assert type(back) is brass.NotFound and "404" in back.message


def test_hierarchy() -> None:
    for cls in WIRE_ERRORS:
        assert issubclass(cls, brass.BrassError) and issubclass(cls, Exception)
    assert issubclass(brass.StatelessnessError, brass.InternalError)
    assert brass.StatelessnessError.code != brass.InternalError.code
    assert len({cls.code for cls in WIRE_ERRORS}) == len(WIRE_ERRORS)


# ---------------------------------------------------------------- public names


def test_all_is_sorted_and_unique() -> None:
    assert brass.__all__ == sorted(brass.__all__)
    assert len(set(brass.__all__)) == len(brass.__all__)


def test_every_name_in_all_exists() -> None:
    missing = [name for name in brass.__all__ if not hasattr(brass, name)]

    assert missing == []


def test_star_import_gives_all() -> None:
    namespace: dict[str, object] = {}
    exec("from brass import *", namespace)

    assert set(brass.__all__) <= set(namespace)
