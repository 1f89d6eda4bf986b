"""The on-board ON–OFF controller: the hybrid automaton of the paper's Fig. 5 (III.D).

Two modes. Drifting, the motors are off until the drifter enters the danger region
``D = {V_shore ≤ shore_s} \\ L``; actuating, it steers along the optimal heading ``L*(x)``
(full thrust ā) until it enters the target region ``L = {V_center ≤ center_s} ∩ C``, then
drifts again. ``D`` excludes ``L``, so a position in both threshold sets is in ``L`` only.

The automaton needs a fix to decide, and a heading to actuate. A fix is *valid* when both
coordinates are finite numbers and the position lies on the policy's grid (within the hull of
the cell centres, where the lookups interpolate); no fix, NaN or ∞, or a position off the grid
is *invalid*. Without a valid fix, or actuating where ``L*`` is undefined, the controller
steers the bearing of the last fix that had one for at most ``hold_s`` after that fix, and
only if it was actuating since; otherwise the motors go off. The physics behind the rule:

- ``D`` exists because the current can beach a drifting drifter within ``shore_s``. A
  drifter that loses its fix while recovering in ``D`` and stops its motors gives that
  recovery up where it is most needed; the bearing it was steering was optimal a few fixes
  ago, at most ``(|w| + ā + b̄)·hold_s`` metres away, and keeps it heading out of ``D``.
- A bearing held for ever is worse than drifting: once the drifter has moved on, ``L*``
  there may point elsewhere, and full thrust (ā, usually faster than the current) along a
  stale bearing can drive it into a bank faster than the water would carry it there. So the
  hold is bounded, and then the motors go off.
- A drifter whose last valid fix was drifting outside ``D`` had more than ``shore_s`` of
  margin and nothing to steer: it keeps drifting, as the automaton would have.

The mode reported always matches the motors (``ACTUATE`` iff a heading is returned): the
paper discards the fixes taken while actuating when it estimates the current, so a mode that
said ``actuate`` with the motors off, or ``drift`` with them on, would corrupt that record.
"""

from __future__ import annotations

import math
from enum import StrEnum
from numbers import Real
from typing import NamedTuple

from app.core.errors import InvalidInput
from app.core.onboard.policy import OnboardPolicy
from app.core.onboard.utm import utm_forward

__all__ = ["DEFAULT_HOLD_S", "MAX_HOLD_S", "Bearing", "Controller", "Mode"]

DEFAULT_HOLD_S = 30.0
"""Seconds a bearing is held without a valid fix or a heading: 15 fixes at the paper's 2 s
period, enough to ride out a GPS dropout under a bridge or tree cover."""

MAX_HOLD_S = 120.0
"""Longest hold accepted, s. At river speeds plus ā (2–3 m/s) a drifter moves 250–350 m in
two minutes, across most of a reach's danger band, and the paper's ``shore_s`` margin is
300 s: a bearing that old is no longer the local ``L*``."""


class Mode(StrEnum):
    """Controller mode, as reported in telemetry."""

    DRIFT = "drift"
    ACTUATE = "actuate"


class Bearing(NamedTuple):
    """A heading the controller steers, and the time of the valid fix it was looked up at."""

    t: float
    """Fix time, seconds on the clock :meth:`Controller.step` is given."""
    heading: tuple[float, float]
    """Unit (east, north) heading in grid axes."""


class Controller:
    """Fig. 5's automaton over one decoded policy, with the bearing it may hold.

    Parameters
    ----------
    policy : OnboardPolicy
        The policy in force (swap it with :func:`~app.core.onboard.selection.select_policy`
        as the tidal window changes; the mode and the held bearing carry over).
    hold_s : float
        How long after the fix that gave it a bearing may still be steered without a valid
        fix or where no heading is defined, s, in ``[0, MAX_HOLD_S]``; 0 never holds.

    Attributes
    ----------
    held : Bearing or None
        The heading last looked up at a valid fix while actuating, with that fix's time;
        None while drifting. A replay that resumes part-way through a track restores it
        along with the mode.
    """

    __slots__ = ("held", "hold_s", "policy")

    def __init__(self, policy: OnboardPolicy, *, hold_s: float = DEFAULT_HOLD_S) -> None:
        if not isinstance(policy, OnboardPolicy):
            raise InvalidInput(f"policy must be an OnboardPolicy, got {type(policy).__name__}")
        if not (_is_number(hold_s) and 0.0 <= hold_s <= MAX_HOLD_S):
            raise InvalidInput(
                f"hold_s must be a number of seconds in [0, {MAX_HOLD_S}], got {hold_s!r}"
            )
        self.policy = policy
        self.hold_s = float(hold_s)
        self.held: Bearing | None = None

    def step(
        self, position: tuple[float, float] | None, mode: Mode | str, *, t: float
    ) -> tuple[Mode, tuple[float, float] | None]:
        """One transition of the automaton at the fix ``position`` taken at time ``t``.

        Parameters
        ----------
        position : (float, float) or None
            ``(x, y)`` in metres in the policy's UTM CRS (see :meth:`step_lonlat`); None when
            the GPS has no fix. NaN, ∞ or a position off the grid is an invalid fix.
        mode : Mode or {"drift", "actuate"}
            The mode :meth:`step` returned last (the drifter's mode). Not consulted on an
            invalid fix: the held bearing already says whether the drifter was actuating.
        t : float
            Fix time, seconds on a monotonic clock, never before the held bearing's fix.

        Returns
        -------
        mode : Mode
            The mode to be in now.
        heading : (float, float) or None
            Unit (east, north) heading in grid axes to steer at full thrust, given exactly
            when the new mode is ``ACTUATE``; None when drifting (motors off). On a valid fix
            it is ``L*`` there; without one, or where ``L*`` is undefined, the held bearing
            while it is at most ``hold_s`` old, else the motors go off (``DRIFT``).
        """
        try:
            mode = Mode(mode)
        except ValueError as e:
            raise InvalidInput(f"mode must be 'drift' or 'actuate', got {mode!r}") from e
        if not _is_number(t) or not math.isfinite(t):
            raise InvalidInput(f"t must be a finite number of seconds, got {t!r}")
        if self.held is not None and t < self.held.t:
            raise InvalidInput(
                f"t = {t!r} s is before the fix at {self.held.t!r} s that gave the held bearing; "
                "fix times must not decrease"
            )
        if not self._valid(position):
            return self._hold(t)
        x, y = position
        if mode is Mode.DRIFT:
            drifts = not self.policy.in_danger(x, y)
        else:
            drifts = self.policy.in_target(x, y)
        if drifts:
            self.held = None
            return Mode.DRIFT, None
        heading = self.policy.heading_at(x, y)
        if heading is None:
            return self._hold(t)
        self.held = Bearing(t, heading)
        return Mode.ACTUATE, heading

    def step_lonlat(
        self, lon: float | None, lat: float | None, mode: Mode | str, *, t: float
    ) -> tuple[Mode, tuple[float, float] | None]:
        """:meth:`step` for a GPS fix in WGS84 degrees, projected into the policy's zone.

        None, NaN or ∞ in either coordinate, or a latitude outside (−90°, 90°), is an invalid
        fix (a garbled sentence must not stop the control loop).
        """
        if not (_finite(lon, "lon") and _finite(lat, "lat") and abs(lat) < 90.0):
            return self.step(None, mode, t=t)
        return self.step(utm_forward(lon, lat, self.policy.meta.grid.epsg), mode, t=t)

    def _valid(self, position: object) -> bool:
        """Whether ``position`` is a valid fix: finite ``(x, y)`` on the policy's grid."""
        if position is None:
            return False
        try:
            x, y = position
        except (TypeError, ValueError):
            raise InvalidInput(
                f"position must be (x, y) in metres or None, got {position!r}"
            ) from None
        return _finite(x, "x") and _finite(y, "y") and self.policy.covers(x, y)

    def _hold(self, t: float) -> tuple[Mode, tuple[float, float] | None]:
        """Steer the held bearing while it is at most ``hold_s`` old, else motors off."""
        if self.held is not None and t - self.held.t <= self.hold_s:
            return Mode.ACTUATE, self.held.heading
        self.held = None
        return Mode.DRIFT, None


def _is_number(value: object) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def _finite(value: object, name: str) -> bool:
    """Whether a fix coordinate is a finite number; None, NaN and ∞ are a lost fix, anything
    else an error."""
    if value is None:
        return False
    if not _is_number(value):
        raise InvalidInput(f"{name} must be a number or None, got {value!r}")
    return math.isfinite(value)
