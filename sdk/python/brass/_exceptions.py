"""Every error that crosses the wire, in one place.

Each class carries the HTTP status the gateway answers with and a stable ``code``; the
client rebuilds the same class from the error body, so ``except brass.NotFound`` works the
same on a robot as inside the platform.

    BrassError                      (500, any error of the platform)
    ├── BadRequest                  (400, malformed JSON or msgpack, bad query)
    ├── Unauthorized                (401, missing or unknown token)
    ├── Forbidden                   (403, the identity may not do this)
    ├── NotFound                    (404, unknown service, version, method, dataset, job)
    ├── Conflict                    (409, a version that exists with another manifest)
    ├── PayloadTooLarge             (413, body over the configured limit)
    ├── ValidationError             (422, inputs of the wrong type, dtype or shape)
    ├── RateLimited                 (429, too many calls; carries retry_after)
    ├── InternalError               (500, a method raised; carries error_id)
    │   └── StatelessnessError      (500, a method changed the service instance)
    ├── ServiceUnavailable          (503, no live worker; carries retry_after)
    ├── DeadlineExceeded            (504, the call did not finish in time)
    └── Cancelled                   (499, a job was cancelled)

``DeclarationError`` is raised at decoration time for a wrongly declared service; it never
crosses the wire.
"""

from __future__ import annotations

from typing import Any, ClassVar


class BrassError(Exception):
    """Base of every Brass error; ``status`` is the HTTP status it maps to."""

    status: ClassVar[int] = 500
    code: ClassVar[str] = "error"

    def __init__(self, message: str, **details: Any) -> None:
        super().__init__(message)
        self.message = message
        self.details = {k: v for k, v in details.items() if v is not None}

    def to_wire(self) -> dict[str, Any]:
        return {"type": type(self).__name__, "status": self.status, "message": self.message,
                "details": self.details}

    def __reduce__(self) -> tuple[Any, ...]:
        return (_rebuild, (type(self).__name__, self.message, self.details))


class BadRequest(BrassError):
    status = 400
    code = "bad_request"


class Unauthorized(BrassError):
    status = 401
    code = "unauthorized"


class Forbidden(BrassError):
    status = 403
    code = "forbidden"


class NotFound(BrassError):
    status = 404
    code = "not_found"


class Conflict(BrassError):
    status = 409
    code = "conflict"


class PayloadTooLarge(BrassError):
    status = 413
    code = "payload_too_large"


class ValidationError(BrassError):
    status = 422
    code = "validation_error"


class RateLimited(BrassError):
    status = 429
    code = "rate_limited"


class Cancelled(BrassError):
    status = 499
    code = "cancelled"


class InternalError(BrassError):
    status = 500
    code = "internal_error"


class StatelessnessError(InternalError):
    code = "statelessness_violation"


class ServiceUnavailable(BrassError):
    status = 503
    code = "service_unavailable"


class DeadlineExceeded(BrassError):
    status = 504
    code = "deadline_exceeded"


class DeclarationError(TypeError):
    """A service, method or data resource is declared wrongly (raised at decoration time)."""


_WIRE_CLASSES: dict[str, type[BrassError]] = {
    cls.__name__: cls
    for cls in (BrassError, BadRequest, Unauthorized, Forbidden, NotFound, Conflict,
                PayloadTooLarge, ValidationError, RateLimited, Cancelled, InternalError,
                StatelessnessError, ServiceUnavailable, DeadlineExceeded)
}


def _rebuild(type_name: str, message: str, details: dict[str, Any]) -> BrassError:
    return _WIRE_CLASSES.get(type_name, BrassError)(message, **details)


def error_from_wire(body: dict[str, Any], status: int = 500) -> BrassError:
    """Rebuild the exception a server sent (``{"error": {...}}`` or its inner dict)."""
    err = body.get("error", body) if isinstance(body, dict) else {}
    if not isinstance(err, dict):
        return BrassError(f"server answered {status} with an unreadable error body")
    cls = _WIRE_CLASSES.get(str(err.get("type")))
    if cls is None:
        cls = next((c for c in _WIRE_CLASSES.values() if c.status == status), BrassError)
    details = err.get("details") or {}
    return cls(str(err.get("message", f"server answered {status}")), **details)
