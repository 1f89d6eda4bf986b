"""Which of a drifter's policies applies now (paper III.B: one policy per tidal window).

Each policy carries a validity range on a cycle (UTC time of day, or tidal phase) that may
wrap past the end of the cycle. The rule, also in docs/policy-format.md:

1. Among the policies whose range contains the value, the one whose range opened most
   recently wins (a narrow window overrides an all-day default that opened earlier).
2. In a gap covered by no range, the policy whose range is nearest along the cycle (to its
   start or to its end) wins: the tidal state it was computed for is the closest one.
3. Ties go to the policy listed first, so the choice is deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol, TypeVar

from app.core.errors import InvalidInput
from app.core.onboard.format import VALIDITY_PERIODS, PolicyMeta

__all__ = ["seconds_of_day", "select_policy"]


class _HasMeta(Protocol):
    @property
    def meta(self) -> PolicyMeta: ...


P = TypeVar("P", bound=_HasMeta)


def select_policy(policies: Sequence[P], value: float, kind: str = "time_of_day") -> P:
    """The policy that applies at ``value`` on the ``kind`` cycle.

    Parameters
    ----------
    policies : sequence of OnboardPolicy (or anything with ``meta.validity``)
        Policies whose validity has another kind are ignored.
    value : float
        UTC seconds since midnight for ``"time_of_day"`` (see :func:`seconds_of_day`),
        degrees for ``"tidal_phase"``; reduced modulo the cycle.
    kind : {"time_of_day", "tidal_phase"}

    Raises
    ------
    InvalidInput
        Unknown kind, non-finite value, or no policy of that kind.
    """
    if kind not in VALIDITY_PERIODS:
        raise InvalidInput(f"kind must be one of {tuple(VALIDITY_PERIODS)}, got {kind!r}")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidInput(f"value must be a finite number, got {value!r}")
    usable = [p for p in policies if p.meta.validity.kind == kind]
    if not usable:
        raise InvalidInput(f"none of the {len(policies)} policies has a {kind} validity")
    containing = [p for p in usable if p.meta.validity.distance(value) == 0.0]
    if containing:
        return min(containing, key=lambda p: p.meta.validity.since_start(value))
    return min(usable, key=lambda p: p.meta.validity.distance(value))


def seconds_of_day(unix_time: float) -> float:
    """UTC seconds since midnight of a UNIX time (seconds since 1970-01-01T00:00Z)."""
    return unix_time % 86400.0
