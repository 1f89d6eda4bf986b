"""Request rate limits (OWASP API4, API2): token buckets per authenticated principal, and per
client address for failed authentications.

Every authenticated request takes one token from its principal's bucket: a drifter's (keyed
by drifter id) or an operator token's (keyed by token id). A bucket holds at most ``burst``
tokens and gains ``rate`` per second; an empty bucket answers 429 with ``Retry-After``, the
whole seconds until the next token. A credential that does not authenticate (unknown or
revoked token, bad signature, unknown OsmAnd id) takes a token from its client address's
bucket; while that bucket is empty, every credential from the address is answered 429
*before* it is checked, so guesses cannot go faster than its rate.

The buckets live in the process: with several API processes behind a proxy, a client that is
spread over them gets up to ``processes ×`` the configured rate (``docs/security.md``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from fastapi import HTTPException, status

__all__ = ["Bucket", "RateLimited", "RateLimits"]

MAX_KEYS = 65_536
"""Keys remembered per bucket kind; past it, full buckets (which hold nothing) are forgotten,
then the least recently used half."""


class RateLimited(HTTPException):
    """429 with ``Retry-After``, naming whose limit it is."""

    def __init__(self, who: str, rate: float, burst: int, wait_s: float) -> None:
        retry = max(1, math.ceil(wait_s))
        super().__init__(
            status.HTTP_429_TOO_MANY_REQUESTS,
            f"too many requests for {who}: the limit is {rate:g} per second with bursts of "
            f"{burst}; retry in {retry} s",
            headers={"Retry-After": str(retry)},
        )


@dataclass
class Bucket:
    """Token buckets of one kind, by key; safe to use from the request threads at once."""

    rate: float
    burst: int
    clock: Callable[[], float] = time.monotonic

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self._state: dict[object, tuple[float, float]] = {}  # key -> (tokens, at)

    def _tokens(self, key: object, now: float) -> float:
        tokens, at = self._state.get(key, (float(self.burst), now))
        return min(float(self.burst), tokens + (now - at) * self.rate)

    def wait(self, key: object) -> float:
        """Seconds until ``key`` has a token (0: it has one now). Takes nothing."""
        with self._lock:
            tokens = self._tokens(key, self.clock())
        return 0.0 if tokens >= 1.0 else (1.0 - tokens) / self.rate

    def take(self, key: object) -> float:
        """Take a token for ``key``: 0 when there was one, else the seconds until there is."""
        with self._lock:
            now = self.clock()
            tokens = self._tokens(key, now)
            if tokens < 1.0:
                self._state[key] = (tokens, now)
                return (1.0 - tokens) / self.rate
            self._state.pop(key, None)  # re-inserted last: the dict is in order of use
            self._state[key] = (tokens - 1.0, now)
            if len(self._state) > MAX_KEYS:
                self._forget(now)
            return 0.0

    def _forget(self, now: float) -> None:
        full = [k for k in self._state if self._tokens(k, now) >= self.burst]
        for key in full:
            del self._state[key]
        if len(self._state) > MAX_KEYS // 2:
            for key in list(self._state)[: len(self._state) // 2]:
                del self._state[key]


class RateLimits:
    """The buckets of one API process, from its settings."""

    def __init__(self, settings, clock: Callable[[], float] = time.monotonic) -> None:
        self.device = Bucket(settings.rate_device_per_s, settings.rate_device_burst, clock)
        self.operator = Bucket(settings.rate_operator_per_s, settings.rate_operator_burst, clock)
        self.failures = Bucket(
            settings.rate_auth_failures_per_s, settings.rate_auth_failures_burst, clock
        )

    @staticmethod
    def _check(bucket: Bucket, key: object, who: str) -> None:
        wait = bucket.take(key)
        if wait:
            raise RateLimited(who, bucket.rate, bucket.burst, wait)

    def device_request(self, drifter_id: int, name: str) -> None:
        self._check(self.device, drifter_id, f"drifter {name!r}")

    def operator_request(self, token_id: int, name: str) -> None:
        self._check(self.operator, token_id, f"operator token {name!r}")

    def before_credentials(self, address: str) -> None:
        """Refuse any credential from ``address`` while its failures bucket is empty."""
        wait = self.failures.wait(address)
        if wait:
            raise RateLimited(
                f"client address {address} after failed authentications",
                self.failures.rate, self.failures.burst, wait,
            )  # fmt: skip

    def failed_credentials(self, address: str) -> None:
        self.failures.take(address)
