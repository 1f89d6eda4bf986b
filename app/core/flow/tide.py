"""River discharge modulated by the M2 tide, to pick the steady flow of a tidal window.

A tidal window is solved as a steady current; its discharge follows
``Q(t) = Q_mean + Q_tide · cos(2π (t − t0) / T_M2)`` with the principal lunar semi-diurnal period
``T_M2 = 12.42 h``. When ``Q_tide > Q_mean`` the discharge turns negative around low phase: the
flood reverses the river.

Tidal phase is in degrees in ``[0, 360)`` everywhere (window flows, policy validity, the API):
0° is the largest (peak ebb) discharge, 180° the smallest (peak flood). A mission states its
harmonic reference as an *epoch*, the UTC instant of phase 0°; :func:`tidal_phase` gives the
phase of any UNIX time from it, which is how a drifter picks a ``tidal_phase`` policy from its
GPS clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from datetime import UTC, datetime

from app.core.errors import InvalidInput

# The phase of a clock time is computed on board too (a drifter selects its policy with it):
# the one definition lives in the standard-library-only on-board package.
from app.core.onboard.selection import T_M2, tidal_phase

__all__ = ["EPOCH_ZERO", "T_M2", "TidalDischarge", "format_epoch", "parse_epoch", "tidal_phase"]

EPOCH_ZERO = "1970-01-01T00:00:00Z"
"""The tidal epoch of a mission that states none (the UNIX epoch)."""


def parse_epoch(value: object, what: str = "tidal_epoch") -> float:
    """UNIX time (s) of an ISO-8601 instant with a UTC offset (``2026-12-01T00:00:00Z``);
    InvalidInput naming ``what`` for anything else (a naive time has no instant)."""
    if isinstance(value, datetime):
        instant = value
    elif isinstance(value, str):
        try:
            instant = datetime.fromisoformat(value.strip())
        except ValueError:
            raise InvalidInput(
                f"{what} must be an ISO-8601 UTC instant such as {EPOCH_ZERO}, got {value[:40]!r}"
            ) from None
    else:
        raise InvalidInput(f"{what} must be an ISO-8601 UTC instant string, got {value!r}")
    if instant.utcoffset() is None:
        raise InvalidInput(f"{what} {str(value)[:40]!r} has no UTC offset: end it with Z or +00:00")
    return instant.timestamp()


def format_epoch(unix_time: float) -> str:
    """The ISO-8601 UTC form (``…Z``, to the microsecond if needed) of a UNIX time."""
    text = datetime.fromtimestamp(unix_time, UTC).isoformat()
    return text.replace("+00:00", "Z")


@dataclass(frozen=True)
class TidalDischarge:
    """Discharge ``Q(t) = mean + amplitude · cos(2π (t − t0) / period)``, m³/s.

    Attributes
    ----------
    mean : float
        Tidally averaged (river) discharge, m³/s.
    amplitude : float
        Tidal discharge amplitude, m³/s, ≥ 0.
    t0 : float
        Time of the largest (ebb) discharge, s, on the same clock as the times passed in
        (e.g. seconds since the Unix epoch).
    period : float
        Tidal period, s; the M2 period by default.
    """

    mean: float
    amplitude: float
    t0: float = 0.0
    period: float = T_M2

    def __post_init__(self) -> None:
        for name in ("mean", "amplitude", "t0", "period"):
            value = getattr(self, name)
            try:
                finite = math.isfinite(value)
            except TypeError:
                finite = False
            if not finite:
                raise InvalidInput(f"tidal {name} must be a finite number, got {value!r}")
        if self.amplitude < 0:
            raise InvalidInput(f"tidal amplitude must be ≥ 0 m³/s, got {self.amplitude}")
        if self.period <= 0:
            raise InvalidInput(f"tidal period must be > 0 s, got {self.period}")

    def at(self, t: float) -> float:
        """Discharge at time ``t`` (s), m³/s."""
        return self.mean + self.amplitude * math.cos(2.0 * math.pi * (t - self.t0) / self.period)

    def at_phase(self, phase: float) -> float:
        """Discharge at tidal ``phase`` degrees after ``t0`` (0° = peak ebb, 180° = peak
        flood), m³/s."""
        return self.mean + self.amplitude * math.cos(math.radians(phase))

    def window_mean(self, start: float, end: float) -> float:
        """Mean discharge over the window ``[start, end]`` (s), m³/s, by the exact integral."""
        if not end > start:
            raise InvalidInput(f"tidal window must end after it starts, got [{start}, {end}]")
        omega = 2.0 * math.pi / self.period
        swing = math.sin(omega * (end - self.t0)) - math.sin(omega * (start - self.t0))
        return self.mean + self.amplitude * swing / (omega * (end - start))
