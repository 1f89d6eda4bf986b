"""Which of a drifter's policies applies now (paper III.B: one policy per tidal window).

Each policy carries a validity range on a cycle (UTC time of day, or tidal phase) that may
wrap past the end of the cycle. The rule, also in docs/policy-format.md:

1. Among the policies whose range contains the value, the one whose range opened most
   recently wins (a narrow window overrides an all-day default that opened earlier).
2. In a gap covered by no range, the policy whose range is nearest along the cycle (to its
   start or to its end) wins: the tidal state it was computed for is the closest one.
3. Ties go to the policy listed first, so the choice is deterministic.

:func:`select_at` applies it to a UTC clock: seconds of the day for ``time_of_day``
policies, the tidal phase of the mission's reference (:func:`~app.core.flow.tide.tidal_phase`,
epoch and M2 period in the drifter's manifest) for ``tidal_phase`` policies.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol, TypeVar

from app.core.errors import InvalidInput
from app.core.onboard.format import VALIDITY_PERIODS, PolicyMeta

__all__ = [
    "T_M2",
    "clock_kind",
    "clock_value",
    "seconds_of_day",
    "select_at",
    "select_policy",
    "tidal_phase",
]

T_M2 = 44712.0
"""Period of the M2 tidal constituent, s (12.42 h)."""


def tidal_phase(unix_time: float, epoch: float = 0.0, period: float = T_M2) -> float:
    """Tidal phase, degrees in ``[0, 360)``, of a UNIX time (s) for a reference whose phase 0°
    (peak ebb discharge) falls at UNIX time ``epoch`` (s), with ``period`` (s, M2 default)."""
    for name, value in (("unix_time", unix_time), ("epoch", epoch), ("period", period)):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise InvalidInput(
                f"tidal_phase: {name} must be a finite number of seconds, got {value!r}"
            )
    if not period > 0:
        raise InvalidInput(f"tidal_phase: period must be > 0 s, got {period}")
    phase = 360.0 * (((unix_time - epoch) / period) % 1.0)
    return 0.0 if phase >= 360.0 else phase  # a round-off just below a whole cycle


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


def clock_kind(policies: Sequence[P]) -> str:
    """The one validity kind of a manifest's policies; InvalidInput if they mix kinds (a
    clock cannot say which cycle a time of day and a tidal phase share) or there are none."""
    kinds = list(dict.fromkeys(p.meta.validity.kind for p in policies))
    if len(kinds) != 1:
        raise InvalidInput(
            "the policies must all be valid by one kind, time_of_day or tidal_phase, to be "
            f"selected from a clock; got {kinds or 'no policy'}"
        )
    return kinds[0]


def clock_value(kind: str, unix_time: float, tidal_epoch: float = 0.0) -> float:
    """The position of UNIX time ``unix_time`` (s) on the ``kind`` cycle: UTC seconds of the
    day, or degrees of tidal phase from ``tidal_epoch`` (UNIX s of phase 0°, M2 period)."""
    if kind == "tidal_phase":
        return tidal_phase(unix_time, tidal_epoch, T_M2)
    if kind == "time_of_day":
        return seconds_of_day(unix_time)
    raise InvalidInput(f"kind must be one of {tuple(VALIDITY_PERIODS)}, got {kind!r}")


def select_at(policies: Sequence[P], unix_time: float, tidal_epoch: float = 0.0) -> P:
    """The policy in force at UNIX time ``unix_time`` (s): :func:`select_policy` on the cycle
    of the policies' validity kind (:func:`clock_kind`, :func:`clock_value`)."""
    kind = clock_kind(policies)
    return select_policy(policies, clock_value(kind, unix_time, tidal_epoch), kind)


def seconds_of_day(unix_time: float) -> float:
    """UTC seconds since midnight of a UNIX time (seconds since 1970-01-01T00:00Z)."""
    return unix_time % 86400.0
