"""The on-board ON–OFF controller: the hybrid automaton of the paper's Fig. 5 (III.D).

Two modes. Drifting, the motors are off until the drifter enters the danger region
``D = {V_shore ≤ shore_s} \\ L``; actuating, it steers along the optimal heading ``L*(x)``
(full thrust ā) until it enters the target region ``L = {V_center ≤ center_s} ∩ C``, then
drifts again. ``D`` excludes ``L``, so a position in both threshold sets is in ``L`` only.
"""

from __future__ import annotations

from enum import StrEnum

from app.core.errors import InvalidInput
from app.core.onboard.policy import OnboardPolicy
from app.core.onboard.utm import utm_forward

__all__ = ["Controller", "Mode"]


class Mode(StrEnum):
    """Controller mode, as reported in telemetry."""

    DRIFT = "drift"
    ACTUATE = "actuate"


class Controller:
    """Fig. 5's automaton over one decoded policy; holds no state besides the policy.

    Parameters
    ----------
    policy : OnboardPolicy
        The policy in force (swap it with :func:`~app.core.onboard.selection.select_policy`
        as the tidal window changes; the mode carries over).
    """

    __slots__ = ("policy",)

    def __init__(self, policy: OnboardPolicy) -> None:
        if not isinstance(policy, OnboardPolicy):
            raise InvalidInput(f"policy must be an OnboardPolicy, got {type(policy).__name__}")
        self.policy = policy

    def step(
        self, position: tuple[float, float], mode: Mode | str
    ) -> tuple[Mode, tuple[float, float] | None]:
        """One transition of the automaton at ``position``.

        Parameters
        ----------
        position : (float, float)
            ``(x, y)`` in metres in the policy's UTM CRS (see :meth:`step_lonlat`).
        mode : Mode or {"drift", "actuate"}
            The mode the drifter is in.

        Returns
        -------
        mode : Mode
            The mode to be in now.
        heading : (float, float) or None
            Unit (east, north) heading in grid axes to steer at full thrust when the new mode
            is ``ACTUATE``; None when drifting (motors off). Actuating where no heading is
            defined (outside the grid, or no corner has one) also gives None: keep the
            previous bearing.
        """
        try:
            mode = Mode(mode)
        except ValueError as e:
            raise InvalidInput(f"mode must be 'drift' or 'actuate', got {mode!r}") from e
        x, y = position
        if mode is Mode.DRIFT:
            if not self.policy.in_danger(x, y):
                return Mode.DRIFT, None
        elif self.policy.in_target(x, y):
            return Mode.DRIFT, None
        return Mode.ACTUATE, self.policy.heading_at(x, y)

    def step_lonlat(
        self, lon: float, lat: float, mode: Mode | str
    ) -> tuple[Mode, tuple[float, float] | None]:
        """:meth:`step` for a GPS fix in WGS84 degrees, projected into the policy's zone."""
        return self.step(utm_forward(lon, lat, self.policy.meta.grid.epsg), mode)
