"""Limits that keep one caller or one slow service from taking the platform down: a token
bucket per identity (429 with Retry-After) and a bound on the requests waiting for each
service version (503 with Retry-After, instead of a queue that grows until memory runs out).

Both are decided in the gateway process without a Redis round trip: the buckets are per
process (N gateway processes allow N times the rate), and queue depths are the broker's
view, refreshed every second.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from brass._exceptions import RateLimited, ServiceUnavailable

MAX_BUCKETS = 100_000


@dataclass
class _Bucket:
    tokens: float
    updated: float


@dataclass
class Limits:
    rate_per_s: float
    burst: float
    max_queue: int
    _buckets: dict[str, _Bucket] = field(default_factory=dict)

    def take(self, identity: str, exempt: bool = False) -> None:
        """Spend one call of ``identity``'s budget, or raise RateLimited. Admin identities
        (the operators) are ``exempt``."""
        if self.rate_per_s <= 0 or exempt:
            return
        now = time.monotonic()
        bucket = self._buckets.get(identity)
        if bucket is None:
            if len(self._buckets) >= MAX_BUCKETS:
                self._buckets.clear()
            bucket = self._buckets[identity] = _Bucket(self.burst, now)
        bucket.tokens = min(self.burst, bucket.tokens + (now - bucket.updated) * self.rate_per_s)
        bucket.updated = now
        if bucket.tokens < 1:
            wait = math.ceil((1 - bucket.tokens) / self.rate_per_s)
            raise RateLimited(f"{identity} is over its rate of {self.rate_per_s:g} calls/s; "
                              f"retry in {wait} s", retry_after=wait)
        bucket.tokens -= 1

    def admit(self, service: str, queued: int) -> None:
        """Refuse new work for ``service`` while ``queued`` requests already wait for it."""
        if self.max_queue and queued >= self.max_queue:
            raise ServiceUnavailable(f"{service} has {queued} requests waiting (the limit is "
                                     f"{self.max_queue}); retry shortly or scale it",
                                     retry_after=1)
