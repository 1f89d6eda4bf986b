"""River discharge modulated by the M2 tide, to pick the steady flow of a tidal window.

A tidal window is solved as a steady current; its discharge follows
``Q(t) = Q_mean + Q_tide · cos(2π (t − t0) / T_M2)`` with the principal lunar semi-diurnal period
``T_M2 = 12.42 h``. When ``Q_tide > Q_mean`` the discharge turns negative around low phase: the
flood reverses the river.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.core.errors import InvalidInput

__all__ = ["T_M2", "TidalDischarge"]

T_M2 = 44712.0
"""Period of the M2 tidal constituent, s (12.42 h)."""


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
        """Discharge at ``phase`` cycles after ``t0`` (0 = peak ebb, 0.5 = peak flood), m³/s."""
        return self.at(self.t0 + phase * self.period)

    def window_mean(self, start: float, end: float) -> float:
        """Mean discharge over the window ``[start, end]`` (s), m³/s, by the exact integral."""
        if not end > start:
            raise InvalidInput(f"tidal window must end after it starts, got [{start}, {end}]")
        omega = 2.0 * math.pi / self.period
        swing = math.sin(omega * (end - self.t0)) - math.sin(omega * (start - self.t0))
        return self.mean + self.amplitude * swing / (omega * (end - start))
