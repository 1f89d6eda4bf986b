"""A fleet simulation's configuration and results: the stress options and their limits
(:class:`FleetConfig`), one rollout's trajectories and outcomes (:class:`FleetResult`) and the
current through the tide (:class:`TideCurrent`); see :mod:`app.core.simulate`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.core.errors import InvalidInput
from app.core.flow.tide import TidalDischarge

__all__ = [
    "DISTURBANCES",
    "LIMITS",
    "THROUGH_TIDE_LEAD_S",
    "FleetConfig",
    "FleetResult",
    "TideCurrent",
]


DISTURBANCES = ("constant", "gusty", "worst")
"""``constant``: a random direction and magnitude in ``[b̄/2, b̄]`` per drifter; ``gusty``:
that mean plus an Ornstein–Uhlenbeck gust (60 s correlation), clipped to ``b̄``; ``worst``:
``b̄`` straight toward the nearest hazard at every instant (``b̄`` here is the simulated wind
speed, ``FleetConfig.b_max``)."""


LIMITS = {
    "b_max": (0.0, 5.0),
    "current_error": (0.0, 1.0),
    "gps_sigma": (0.0, 1000.0),
    "fix_interval": (0.0, 3600.0),
    "actuator_response": (0.0, 3600.0),
}
"""Physical range of each stress option of :class:`FleetConfig` (inclusive; ``fix_interval``
must be above 0): wind speed m/s, current error (fraction), GPS sigma m, control period s,
actuator response time s."""


_LABELS = {
    "b_max": ("the simulated wind speed b_max", "m/s"),
    "current_error": ("current_error", "(a fraction of the current)"),
    "gps_sigma": ("gps_sigma", "m"),
    "fix_interval": ("the control period fix_interval", "s"),
    "actuator_response": ("actuator_response", "s"),
}


THROUGH_TIDE_LEAD_S = 600.0
"""A through-tide run starts this long (s) before the validity range of its starting window
ends (:meth:`TideCurrent.start_before_end`), so every drifter still in the reach then switches
policy once at least (the demo's drifters take 30-50 min down the reach)."""


@dataclass(frozen=True, eq=False)
class TideCurrent:
    """The simulated current through the tide: ``w(x, t) = unit(x)·Q(start + t)``.

    Attributes
    ----------
    unit_u, unit_v : ndarray, shape (ny, nx)
        The synthetic current for 1 m³/s, m/s per m³/s.
    discharge : TidalDischarge
        ``Q`` of UNIX time, m³/s; its ``t0`` is the mission's tidal epoch (phase 0°).
    start : float
        UNIX time (s) of the run's ``t = 0``.
    """

    unit_u: np.ndarray
    unit_v: np.ndarray
    discharge: TidalDischarge
    start: float

    @property
    def tidal_epoch(self) -> float:
        return self.discharge.t0

    def discharge_at(self, t: float) -> float:
        """``Q`` at ``t`` s into the run, m³/s."""
        return self.discharge.at(self.start + t)

    def field(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The modelled current ``(u, v)`` at ``t`` s into the run, m/s."""
        q = self.discharge_at(t)
        return self.unit_u * q, self.unit_v * q

    @staticmethod
    def start_before_end(end_phase: float, tidal_epoch: float, lead_s: float) -> float:
        """The UNIX time ``lead_s`` before the first instant after ``tidal_epoch`` at tidal
        phase ``end_phase`` degrees (where a validity range ending there ends)."""
        period = TidalDischarge(0.0, 0.0).period
        return tidal_epoch + end_phase / 360.0 * period - lead_s


@dataclass(frozen=True)
class FleetConfig:
    """How a fleet is launched and disturbed.

    Attributes
    ----------
    assignments : mapping of str to int
        Path choice → number of drifters, interleaved along the launch line.
    launch : ((x, y), (x, y))
        Ends of the launch line, metres in the grid's CRS.
    a_max, b_max : float
        Thrust of the drifters and the simulated wind speed (the disturbance's magnitude,
        independent of the policies' design ``b̄``), m/s; ``b_max`` in [0, 5].
    disturbance : one of :data:`DISTURBANCES`
    seed : int
        Seeds positions, disturbances, GPS noise and the current error; the passive baseline
        reuses it.
    gps_sigma : float
        Standard deviation of the GPS noise per axis, m, in [0, 1000].
    fix_interval, dt, max_time : float
        Seconds between fixes (the control period, at most 3600), integration step, longest
        simulated time.
    current_error : float
        F in [0, 1]: the simulated current is ``(1 ± F)·w + δw`` (module docstring).
    actuator_response : float
        τ, s, in [0, 3600]: first-order lag of the delivered thrust; 0 = instantaneous.
    through_tide : bool
        The current follows the tide (a :class:`TideCurrent` given to the rollout) and each
        drifter selects among all its path choice's policies by its clock (module docstring).
    """

    assignments: Mapping[str, int]
    launch: tuple[tuple[float, float], tuple[float, float]]
    a_max: float
    b_max: float
    disturbance: str = "constant"
    seed: int = 0
    gps_sigma: float = 2.0
    fix_interval: float = 2.0
    dt: float = 1.0
    max_time: float = 7200.0
    current_error: float = 0.0
    actuator_response: float = 0.0
    through_tide: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.through_tide, bool):
            raise InvalidInput(f"through_tide must be true or false, got {self.through_tide!r}")
        for name, (low, high) in LIMITS.items():
            value = getattr(self, name)
            label, unit = _LABELS[name]
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise InvalidInput(f"{label} must be a number {unit}, got {value!r}")
            if not (np.isfinite(value) and low <= value <= high):
                raise InvalidInput(
                    f"{label} must be a finite number in [{low:g}, {high:g}] {unit}, got {value}"
                )
        if not self.fix_interval > 0:
            raise InvalidInput(
                f"the control period fix_interval must be above 0 s, got {self.fix_interval}"
            )
        if self.disturbance not in DISTURBANCES:
            raise InvalidInput(
                f"disturbance must be one of {DISTURBANCES}, got {self.disturbance!r}"
            )
        if not self.assignments or any(int(n) < 0 for n in self.assignments.values()):
            raise InvalidInput("assignments must give a non-negative count per path choice")
        if sum(self.assignments.values()) == 0:
            raise InvalidInput("the fleet has no drifter")
        if not (self.a_max > 0 and np.isfinite(self.a_max) and 0 <= self.b_max):
            raise InvalidInput("a_max must be a finite number > 0 m/s and b_max ≥ 0 m/s")
        if not (0 < self.dt <= self.fix_interval <= self.max_time):
            raise InvalidInput(
                f"need 0 < dt ≤ fix_interval (the control period) ≤ max_time, got dt "
                f"{self.dt:g} s, fix_interval {self.fix_interval:g} s, max_time "
                f"{self.max_time:g} s"
            )


@dataclass(frozen=True, eq=False)
class FleetResult:
    """Trajectories and outcomes of one rollout.

    Attributes
    ----------
    paths : list of str
        Assigned path choice per drifter.
    times : ndarray, shape (k,)
        Fix times, s.
    positions : ndarray, shape (k, n, 2)
        True positions at the fix times, metres (NaN after exiting).
    actuating : ndarray of bool, shape (k, n)
        Motors on during the interval after each fix.
    beached, entered_shore, exit_time, branch, motors_off_fraction : per drifter
        ``entered_shore``: entered its own path choice's ``T_shore`` (the policy's unsafe
        cells), which includes barriers drawn across the branch it must not take.
    switches : list of (float, int, str, str), or None
        Through the tide: each policy switch as (fix time s, drifter, window before, window
        after), in time order; None otherwise.
    """

    paths: list[str]
    times: np.ndarray
    positions: np.ndarray
    actuating: np.ndarray
    beached: np.ndarray
    entered_shore: np.ndarray
    exit_time: np.ndarray
    branch: list[str | None]
    motors_off_fraction: np.ndarray
    switches: list[tuple[float, int, str, str]] | None = None

    @property
    def reached_assigned(self) -> np.ndarray:
        return np.array(
            [
                b == p and not beached
                for b, p, beached in zip(self.branch, self.paths, self.beached, strict=True)
            ]
        )

    def metrics(self) -> dict[str, Any]:
        """Fleet metrics: counts, the fleet-mean fraction of time with motors off, per path."""
        per_path = {}
        for path in dict.fromkeys(self.paths):
            idx = [k for k, p in enumerate(self.paths) if p == path]
            per_path[path] = {
                "drifters": len(idx),
                "reached_assigned": int(self.reached_assigned[idx].sum()),
                "beached": int(self.beached[idx].sum()),
            }
        exited = self.exit_time[np.isfinite(self.exit_time)]
        extra = {}
        if self.switches is not None:
            times = sorted({t for t, *_ in self.switches})
            extra["policy_switches"] = {
                "count": len(self.switches),
                "drifters": len({d for _, d, *_ in self.switches}),
                "times_s": times,
                "windows": sorted({(a, b) for *_, a, b in self.switches}),
            }
        return extra | {
            "drifters": len(self.paths),
            "reached_assigned": int(self.reached_assigned.sum()),
            "beached": int(self.beached.sum()),
            "entered_shore": int(self.entered_shore.sum()),
            "motors_off_fraction": float(self.motors_off_fraction.mean()),
            "mean_exit_time_s": float(exited.mean()) if exited.size else None,
            "branches": {b: self.branch.count(b) for b in sorted({b for b in self.branch if b})},
            "per_path": per_path,
        }
