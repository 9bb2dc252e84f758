"""What a running method can reach: its request id, progress reporting and cancellation.

One ``CallContext`` is attached to the service instance for the duration of a call (or of
``@startup``); ``Service.__setattr__`` reads it to enforce statelessness.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

PROGRESS_INTERVAL_S = 0.1
CANCEL_CHECK_INTERVAL_S = 0.2


@dataclass
class CallContext:
    request_id: str
    method: str
    in_startup: bool = False
    on_progress: Callable[[float, str], None] | None = None
    check_cancelled: Callable[[], bool] | None = None
    # service-to-service calls: (service, method, args, kwargs, timeout) -> outputs
    peer_call: Callable[..., Any] | None = None
    identity: str = ""  # the end-user the call is made for
    _last_progress: float = field(default=0.0, repr=False)
    _last_cancel_check: float = field(default=0.0, repr=False)
    _cancelled: bool = field(default=False, repr=False)

    def report_progress(self, fraction: float, message: str) -> None:
        now = time.monotonic()
        # Throttled: a tight loop reporting every item must not hammer the broker.
        if self.on_progress and (fraction >= 1.0 or now - self._last_progress
                                 >= PROGRESS_INTERVAL_S):
            self._last_progress = now
            self.on_progress(fraction, message)

    def call(self, service: str, method: str, args: tuple[Any, ...], kwargs: dict[str, Any],
             timeout_s: float | None) -> Any:
        if self.peer_call is None or self.in_startup:
            from ._exceptions import BadRequest

            raise BadRequest("self.call is available inside a served method only")
        return self.peer_call(service, method, args, kwargs, timeout_s)

    def is_cancelled(self) -> bool:
        now = time.monotonic()
        if not self._cancelled and self.check_cancelled and (
                now - self._last_cancel_check >= CANCEL_CHECK_INTERVAL_S):
            self._last_cancel_check = now
            self._cancelled = self.check_cancelled()
        return self._cancelled
