"""The robustness margin: the worst-case wind speed up to which no simulated drifter beaches,
found by bisection (:func:`~app.core.simulate.robustness_margin` runs the rollouts)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["MARGIN_TOLERANCE", "Margin", "bisect_margin"]


MARGIN_TOLERANCE = 0.005
"""Width, m/s, of the final bracket of :func:`robustness_margin`'s bisection."""


# -- robustness margin ------------------------------------------------------------------------


@dataclass(frozen=True)
class Margin:
    """The worst-case wind speed up to which no simulated drifter beaches.

    Attributes
    ----------
    margin_m_s : float
        The largest worst-case wind speed tried at which no drifter beached (0 when one
        beaches even without wind).
    beached_above_m_s : float or None
        The smallest tried at which one did (``margin_m_s + tolerance_m_s`` at most); None
        when none did even at ``upper_m_s``.
    tolerance_m_s, upper_m_s : float
        Bisection tolerance and the highest speed tried (``ā`` plus the design ``b̄``).
    capped : bool
        No drifter beached even at ``upper_m_s``: the margin is at least that.
    beached_without_wind : bool
        A drifter beached with no wind at all: the margin is 0.
    probes : tuple of (float, int)
        Each rollout's wind speed and drifters beached, in the order run (a rollout stops at
        its first beaching, so the count is 0 or at least 1, not a full count).
    """

    margin_m_s: float
    beached_above_m_s: float | None
    tolerance_m_s: float
    upper_m_s: float
    capped: bool
    beached_without_wind: bool
    probes: tuple[tuple[float, int], ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "margin_m_s": self.margin_m_s,
            "beached_above_m_s": self.beached_above_m_s,
            "tolerance_m_s": self.tolerance_m_s,
            "upper_m_s": self.upper_m_s,
            "capped": self.capped,
            "beached_without_wind": self.beached_without_wind,
            "rollouts": len(self.probes),
            "probes": [{"wind_speed_m_s": w, "beached": n} for w, n in self.probes],
        }


def bisect_margin(beached: Callable[[float], int], upper: float, tolerance: float) -> Margin:
    """:func:`robustness_margin`'s search on any ``beached(speed) -> count``."""
    probes: list[tuple[float, int]] = []

    def fails(speed: float) -> bool:
        count = beached(speed)
        probes.append((speed, count))
        return count > 0

    def margin(lo, hi, *, capped=False, at_zero=False) -> Margin:
        return Margin(lo, hi, tolerance, upper, capped, at_zero, tuple(probes))

    if not fails(upper):
        return margin(upper, None, capped=True)
    lo, hi, lo_tried = 0.0, upper, False
    while hi - lo > tolerance:
        mid = 0.5 * (lo + hi)
        if fails(mid):
            hi = mid
        else:
            lo, lo_tried = mid, True
    if not lo_tried and fails(0.0):
        return margin(0.0, 0.0, at_zero=True)
    return margin(lo, hi)
