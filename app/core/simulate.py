"""Fleet simulator: Monte Carlo rollouts of the on-board controller in a current.

Each drifter follows ``ẋ = w(x) + a + b`` (RK4, vectorized over the fleet) where ``a`` is the
thrust the controller commands (``ā`` along its heading, or nothing when drifting) and ``b``
a wind/disturbance of magnitude at most the *simulated* wind speed. Every ``fix_interval``
seconds (the control period) each drifter takes a GPS fix with noise, smooths it with the
previous one (the paper's 2-element moving average) and runs the on-board reference
controller (:mod:`app.core.onboard`) on the decoded policy file, so a simulation exercises
exactly what a drifter runs, quantization included. The dynamics are vectorized over the
fleet; the controller runs per drifter per fix, as on board (30 drifters over an hour of river
take a few seconds).

Stress options (issue 12): a simulation need not be the world the policies were solved for.
Each is a field of :class:`FleetConfig`; the defaults reproduce the design conditions exactly
(bit-identical rollouts), and every random draw is seeded by ``seed``.

``b_max`` — wind speed, m/s (``driftnav simulate --wind-speed``, API ``wind_speed_m_s``)
    Magnitude of the simulated disturbance, independent of the design bound ``b̄`` the policy
    files were solved with (callers default it to the mission's ``b̄``). ``constant``: a seeded
    direction and magnitude in ``[M/2, M]`` per drifter; ``gusty``: half that mean plus an
    Ornstein–Uhlenbeck gust, clipped to ``M``; ``worst``: ``M`` toward the nearest hazard.
``current_error`` — F, dimensionless in [0, 1] (``--current-error``, API ``current_error``)
    The simulated ("true") current differs from the modelled one the policies were solved in:
    ``w_true = (1 + s·F)·w + δw``. ``s = ±1`` is a seeded sign (the discharge is off by the
    full ``F``, too high or too low); ``δw`` is a seeded divergence-free perturbation: a random
    stream function ψ (white noise smoothed with a Gaussian of σ = W/2, W the widest channel
    width, so ψ's correlation is ``exp(−r²/W²)``: its correlation length is about a channel
    width) times a taper ``tanh(d/(W/4))`` of the distance ``d`` to the hazard cells, exactly 0
    on every corner of a hazard cell. Velocities are ψ's differences on the cell faces
    (``u = ∂ψ/∂y``, ``v = −∂ψ/∂x``, as :mod:`app.core.flow` does), so the discrete divergence
    of every cell is 0 to round-off, no water crosses a face of a bank, island or shore-region
    cell, and the perturbation carries no net discharge (nor changes how the discharge splits
    between branches: ψ is 0 on every land piece); ψ is free at the open ends of the reach. It
    is scaled so its RMS speed over the water of the reach is ``F`` times the modelled
    current's. See :func:`true_current`.
``gps_sigma`` — m (``--gps-sigma``, API ``gps_sigma_m``)
    Standard deviation of each fix's GPS error per axis (seeded).
``fix_interval`` — control period S, s (``--control-period``, API ``control_period_s``)
    Seconds between fixes; the controller runs at each fix and its command holds until the next.
``actuator_response`` — τ, s (``--actuator-response``, API ``actuator_response_s``)
    The thrust vector delivered follows the commanded one (``ā`` along the heading, or 0) by a
    first-order lag ``dā/dt = (a_cmd − ā)/τ``, integrated exactly over each step (so heading
    changes and switching on or off are gradual); τ = 0 is instantaneous.

``through_tide`` — bool (``--through-tide``, API ``through_tide``)
    The current follows the tidal discharge continuously through the run instead of being
    one window's steady current: ``w(x, t) = unit(x)·Q(start + t)`` (:class:`TideCurrent`;
    the synthetic current is linear in the discharge, so at a window's centre phase it is that
    window's current exactly), and each drifter holds every window's policy and selects the
    one in force from its clock at each fix (:func:`~app.core.onboard.select_at`: tidal phase
    from the mission's epoch), swapping its controller's policy when a validity range ends
    (mode and held bearing carry over). The switches are reported
    (:attr:`FleetResult.switches`). With ``current_error`` F the simulated current is
    ``Q(t)·(1 + s·F)·unit + |Q(t)|·δunit``: the same seeded error, relative to the current at
    each instant.

:func:`robustness_margin` bisects the worst-case wind speed, every other setting and seed kept,
for the largest at which no simulated drifter beaches (to :data:`MARGIN_TOLERANCE`).

A drifter is *beached* when it enters the hazard mask (land, or regions that are shore for
every path choice), and stays there. It has *exited* when it leaves the grid or enters a
cell past the open ends of the reach. The branch it
reached is the last branch region it was in.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import ndimage

from app.core.errors import InvalidInput
from app.core.flow.tide import TidalDischarge
from app.core.grid import Grid
from app.core.onboard import Controller, Mode, OnboardPolicy, clock_kind, select_at
from app.core.policyfile import decode

__all__ = [
    "DISTURBANCES",
    "LIMITS",
    "MARGIN_TOLERANCE",
    "THROUGH_TIDE_LEAD_S",
    "FleetConfig",
    "FleetResult",
    "Margin",
    "TideCurrent",
    "bisect_margin",
    "channel_width",
    "disturbance",
    "face_velocities",
    "in_mask",
    "interleave_paths",
    "rk4_step",
    "robustness_margin",
    "simulate_fleet",
    "stream_perturbation",
    "true_current",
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

MARGIN_TOLERANCE = 0.005
"""Width, m/s, of the final bracket of :func:`robustness_margin`'s bisection."""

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


def simulate_fleet(
    grid: Grid,
    u: np.ndarray,
    v: np.ndarray,
    policies: Mapping[str, bytes],
    hazard: np.ndarray,
    branches: Mapping[str, np.ndarray],
    config: FleetConfig,
    *,
    beyond: np.ndarray | None = None,
    controlled: bool = True,
    tide: TideCurrent | None = None,
) -> FleetResult:
    """Roll the fleet out once.

    Parameters
    ----------
    grid : Grid
    u, v : ndarray, shape (ny, nx)
        Current, m/s.
    policies : mapping of str to bytes (or to a sequence of bytes through the tide)
        Path choice → policy file (format v1) the drifters of that choice run; with
        ``config.through_tide``, every window's policy file of that choice.
    hazard : ndarray of bool, shape (ny, nx)
        Cells where a drifter is beached.
    branches : mapping of str to ndarray of bool
        Branch name (equal to a path choice name) → its cells.
    config : FleetConfig
    beyond : ndarray of bool, shape (ny, nx), optional
        Cells past the open ends of the reach: a drifter entering one has exited.
    controlled : bool
        False gives the passive baseline: same seeds, motors never on.
    tide : TideCurrent, optional
        The current through the tide, required with ``config.through_tide`` (``u``, ``v`` are
        then only checked).
    """
    return _rollout(
        grid, u, v, policies, hazard, branches, config, beyond=beyond, controlled=controlled,
        tide=tide,
    )  # fmt: skip


def _rollout(
    grid: Grid,
    u: np.ndarray,
    v: np.ndarray,
    policies: Mapping[str, bytes],
    hazard: np.ndarray,
    branches: Mapping[str, np.ndarray],
    config: FleetConfig,
    *,
    beyond: np.ndarray | None,
    controlled: bool,
    stop_on_beach: bool = False,
    tide: TideCurrent | None = None,
) -> FleetResult:
    """:func:`simulate_fleet`; ``stop_on_beach`` ends the rollout at the first beaching (all
    :func:`robustness_margin` needs to know)."""
    u, v = grid.check_field(u, "u"), grid.check_field(v, "v")
    missing = sorted(set(config.assignments) - set(policies))
    if missing:
        raise InvalidInput(f"no policy file for path choice(s) {missing}")
    if config.through_tide:
        flow, sets = _through_tide(grid, hazard, config, policies, tide, beyond)
        onboard = {name: ps[0] for name, ps in sets.items()}
        shore = {name: ~decode(_files(data)[0]).safe for name, data in policies.items()}
    else:
        if tide is not None:
            raise InvalidInput("a tidal current was given but through_tide is off")
        if config.current_error > 0:
            u, v = true_current(
                grid, u, v, hazard, config.current_error, config.seed, beyond=beyond
            )
        flow = np.stack([u, v], axis=-1)  # (ny, nx, 2): both components interpolated at once
        onboard = {name: OnboardPolicy.decode(data) for name, data in policies.items()}
        shore = {name: ~decode(data).safe for name, data in policies.items()}
    paths = _interleave(config.assignments)
    n = len(paths)
    controllers = [Controller(onboard[path]) for path in paths]  # each holds its own bearing
    switches: list[tuple[float, int, str, str]] | None = None
    if config.through_tide:
        switches = []
        for d, path in enumerate(paths):  # the policy in force at launch
            controllers[d].policy = select_at(sets[path], tide.start, tide.tidal_epoch)
    members = {name: np.array([p == name for p in paths]) for name in shore}
    rng = np.random.default_rng(config.seed)
    along = np.sort(rng.uniform(0.0, 1.0, n))
    (xa, ya), (xb, yb) = config.launch
    pos = np.column_stack([xa + along * (xb - xa), ya + along * (yb - ya)])
    wind = _Disturbance(config, grid, hazard, rng, n)
    noise = np.random.default_rng(config.seed + 1)

    steps_per_fix = max(1, round(config.fix_interval / config.dt))
    dt = config.fix_interval / steps_per_fix
    n_fix = int(config.max_time / config.fix_interval)
    heading = np.zeros((n, 2))
    modes = [Mode.DRIFT] * n
    active = np.ones(n, bool)
    beached = np.zeros(n, bool)
    entered_shore = np.zeros(n, bool)
    exit_time = np.full(n, np.inf)
    branch: list[str | None] = [None] * n
    last_fix = pos.copy()
    drift_time = np.zeros(n)
    active_time = np.zeros(n)
    times, track, acting = [], [], []
    lag = config.actuator_response > 0
    if lag:
        delivered = np.zeros((n, 2))
        lag_decay = float(np.exp(-dt / config.actuator_response))
        lag_mean = float(-np.expm1(-dt / config.actuator_response) * config.actuator_response / dt)

    for k in range(n_fix):
        t = k * config.fix_interval
        fix = pos + noise.normal(0.0, config.gps_sigma, pos.shape)
        smoothed = 0.5 * (fix + last_fix) if k else fix
        last_fix = fix
        if switches is not None:  # each drifter's on-board selection from its clock
            in_force = {
                name: select_at(ps, tide.start + t, tide.tidal_epoch) for name, ps in sets.items()
            }
            for d in np.flatnonzero(active):
                policy = in_force[paths[d]]
                if policy is not controllers[d].policy:
                    old = controllers[d].policy.meta.window
                    controllers[d].policy = policy  # mode and held bearing carry over
                    switches.append((t, int(d), old, policy.meta.window))
        for d in np.flatnonzero(active):
            if controlled:
                modes[d], new = controllers[d].step((smoothed[d, 0], smoothed[d, 1]), modes[d], t=t)
                if new is not None:
                    heading[d] = new
        on = np.array([m is Mode.ACTUATE for m in modes]) & active
        times.append(t)
        track.append(np.where(active[:, None] | beached[:, None], pos, np.nan))
        acting.append(on.copy())
        thrust = np.where(on[:, None], config.a_max * heading, 0.0)
        was_active = active.copy()
        for s in range(steps_per_fix):
            if lag:  # the delivered thrust relaxes toward the command: its exact step mean
                held = thrust + (delivered - thrust) * lag_mean
                delivered = thrust + (delivered - thrust) * lag_decay
            else:
                held = thrust
            pos = np.where(active[:, None], _rk4(grid, flow, pos, held, wind, t + s * dt, dt), pos)
            cells = _cells(grid, pos)
            outside = active & ~np.isfinite(pos).all(axis=1)
            if beyond is not None:
                outside |= active & _lookup(beyond, cells)
            exit_time[outside] = t + (s + 1) * dt
            active &= ~outside
            for name, mask in shore.items():
                entered_shore |= active & members[name] & _lookup(mask, cells)
            hit = active & _lookup(hazard, cells)
            beached |= hit
            active &= ~hit
            for name, mask in branches.items():
                for d in np.flatnonzero(active & _lookup(mask, cells)):
                    branch[d] = name
        active_time += np.where(was_active, config.fix_interval, 0.0)
        drift_time += np.where(was_active & ~on, config.fix_interval, 0.0)
        if not active.any() or (stop_on_beach and beached.any()):
            break
    off = drift_time / np.maximum(active_time, config.fix_interval)
    return FleetResult(
        paths=paths,
        times=np.array(times),
        positions=np.array(track),
        actuating=np.array(acting),
        beached=beached,
        entered_shore=entered_shore,
        exit_time=exit_time,
        branch=branch,
        motors_off_fraction=off,
        switches=switches,
    )


def _files(data: bytes | Any) -> list[bytes]:
    return [data] if isinstance(data, bytes | bytearray | memoryview) else list(data)


def _through_tide(
    grid: Grid,
    hazard: np.ndarray,
    config: FleetConfig,
    policies: Mapping[str, Any],
    tide: TideCurrent | None,
    beyond: np.ndarray | None,
) -> tuple[Callable[[np.ndarray, float], np.ndarray], dict[str, list[OnboardPolicy]]]:
    """The time-varying current and each path choice's policies, decoded, of a through-tide
    rollout."""
    if not isinstance(tide, TideCurrent):
        raise InvalidInput(
            "through_tide needs the tidal current (tide=TideCurrent: the unit flow and the "
            "discharge through time)"
        )
    unit_u, unit_v = (
        grid.check_field(tide.unit_u, "unit_u"),
        grid.check_field(tide.unit_v, "unit_v"),
    )
    sets = {}
    for name, data in policies.items():
        decoded = [OnboardPolicy.decode(f) for f in _files(data)]
        if not decoded:
            raise InvalidInput(f"path choice {name!r} has no policy file")
        clock_kind(decoded)  # one validity kind: a clock selects on one cycle
        sets[name] = decoded
    stacked = [unit_u, unit_v]
    if config.current_error > 0:
        factor, scale, du, dv = _error_parts(
            grid, unit_u, unit_v, hazard, config.current_error, config.seed, beyond
        )
        stacked = [factor * unit_u, factor * unit_v, scale * du, scale * dv]
    return _TideFlow(grid, np.stack(stacked, axis=-1), tide), sets


class _TideFlow:
    """``w(pos, t) = Q(t)·base(pos) + |Q(t)|·δ(pos)`` (δ: the current error's perturbation,
    absent without one), bilinear in space like a steady current."""

    def __init__(self, grid: Grid, stacked: np.ndarray, tide: TideCurrent) -> None:
        self.grid, self.stacked, self.tide = grid, stacked, tide

    def __call__(self, pos: np.ndarray, t: float) -> np.ndarray:
        q = self.tide.discharge_at(t)
        s = self.grid.interpolate_stacked(self.stacked, pos[:, 0], pos[:, 1])
        if s.shape[-1] == 2:
            return q * s
        return q * s[:, :2] + abs(q) * s[:, 2:]


# Pieces of the rollout for callers that step drifters themselves, one fix at a time, with
# their own clock and controllers (the drifter emulator, app/emulator): the same dynamics,
# disturbance, launch order and cell tests as simulate_fleet.


def interleave_paths(assignments: Mapping[str, int]) -> list[str]:
    """Path choice per launch slot, each choice's drifters spread evenly along the line
    (the order :func:`simulate_fleet` launches them in)."""
    return _interleave(assignments)


def disturbance(
    config: FleetConfig, grid: Grid, hazard: np.ndarray, n: int, rng: np.random.Generator
) -> Callable[[np.ndarray, float], np.ndarray]:
    """The wind of ``config.disturbance`` for ``n`` drifters: ``b(pos, t)``, shape (n, 2), m/s,
    ``|b| ≤ b̄``; ``pos`` has shape (n, 2) in metres and ``t`` is in seconds, non-decreasing.
    Draws its random directions from ``rng``."""
    return _Disturbance(config, grid, hazard, rng, n)


def rk4_step(
    grid: Grid,
    u: np.ndarray,
    v: np.ndarray,
    pos: np.ndarray,
    thrust: np.ndarray,
    wind: Callable[[np.ndarray, float], np.ndarray],
    t: float,
    dt: float,
) -> np.ndarray:
    """Positions, shape (n, 2) in metres, after one RK4 step of ``ẋ = w(x) + a + b`` of
    ``dt`` seconds from time ``t``; ``thrust`` (n, 2) m/s is held over the step, and a
    position off the grid becomes NaN."""
    flow = np.stack([grid.check_field(u, "u"), grid.check_field(v, "v")], axis=-1)
    return _rk4(grid, flow, pos, thrust, wind, t, dt)


def in_mask(grid: Grid, mask: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Whether the cell nearest each position (n, 2), metres, is set in ``mask`` (ny, nx);
    False off the grid and for NaN positions."""
    return _lookup(mask, _cells(grid, pos))


# -- the simulated ("true") current -----------------------------------------------------------


def face_velocities(psi: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocities of a stream function on cell corners, on the cell faces and the cell centres.

    Parameters
    ----------
    psi : ndarray, shape (ny + 1, nx + 1)
        ψ at the cell corners (corner ``[J, I]`` is at ``x0 + (I − ½)dx``, ``y0 + (J − ½)dy``),
        m²/s.
    dx, dy : float
        Cell size, m.

    Returns
    -------
    (u_face, v_face), (u, v)
        ``u_face`` (ny, nx + 1) = ∂ψ/∂y on the x-faces, ``v_face`` (ny + 1, nx) = −∂ψ/∂x on
        the y-faces (m/s); ``u``, ``v`` (ny, nx): the means of each cell's two opposite faces.
        The flux through a cell's faces sums to 0 to round-off for any ψ.
    """
    u_face = np.diff(psi, axis=0) / dy
    v_face = -np.diff(psi, axis=1) / dx
    u = 0.5 * (u_face[:, :-1] + u_face[:, 1:])
    v = 0.5 * (v_face[:-1, :] + v_face[1:, :])
    return (u_face, v_face), (u, v)


def _corners_touching(mask: np.ndarray) -> np.ndarray:
    """Corners (ny + 1, nx + 1) of any cell set in ``mask``."""
    ny, nx = mask.shape
    out = np.zeros((ny + 1, nx + 1), bool)
    for dj in (0, 1):
        for di in (0, 1):
            out[dj : dj + ny, di : di + nx] |= mask
    return out


def channel_width(grid: Grid, hazard: np.ndarray, water: np.ndarray) -> float:
    """Widest channel width, m: twice the largest distance from a ``water`` cell centre to the
    nearest ``hazard`` cell centre (the grid's smaller extent if there is no hazard)."""
    extent = float(min(grid.nx * grid.dx, grid.ny * grid.dy))
    if not hazard.any() or not water.any():
        return extent
    d = ndimage.distance_transform_edt(~hazard, sampling=(grid.dy, grid.dx))
    return float(min(2.0 * d[water].max(), extent))


def stream_perturbation(
    grid: Grid, hazard: np.ndarray, rng: np.random.Generator, *, width: float
) -> np.ndarray:
    """A random stream function on the cell corners, 0 on every corner of a hazard cell.

    White noise smoothed by a Gaussian of σ = ``width``/2 (ψ's correlation is
    ``exp(−r²/width²)``), normalized to unit RMS, times ``tanh(d / (width/4))`` where ``d`` is
    a corner's distance to the nearest corner of a hazard cell.

    Parameters
    ----------
    grid : Grid
    hazard : ndarray of bool, shape (ny, nx)
        Banks, islands, shore regions: no perturbation crosses their faces.
    rng : numpy Generator
        The only source of randomness.
    width : float
        Channel width W, m (> 0).

    Returns
    -------
    ndarray, shape (ny + 1, nx + 1)
        Dimensionless ψ (scale it, then :func:`face_velocities`).
    """
    sigma = 0.5 * width
    noise = rng.standard_normal((grid.ny + 1, grid.nx + 1))
    psi = ndimage.gaussian_filter(noise, sigma=(sigma / grid.dy, sigma / grid.dx), mode="reflect")
    psi /= max(float(np.sqrt(np.mean(psi**2))), np.finfo(float).tiny)
    bank = _corners_touching(np.asarray(hazard, bool))
    if bank.any():
        d = ndimage.distance_transform_edt(~bank, sampling=(grid.dy, grid.dx))
        psi *= np.tanh(d / (0.25 * width))
        psi[bank] = 0.0
    return psi


def true_current(
    grid: Grid,
    u: np.ndarray,
    v: np.ndarray,
    hazard: np.ndarray,
    error: float,
    seed: int,
    *,
    beyond: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The simulated current ``(1 + s·F)·w + δw`` of a modelled current ``w = (u, v)``.

    ``s = ±1`` is drawn from ``seed`` (the discharge is off by the full ``F``, one way or the
    other); ``δw`` is :func:`stream_perturbation`'s velocity on the cell centres, scaled so that
    its RMS speed over the water of the reach (cells not in ``hazard`` nor ``beyond``) is ``F``
    times the RMS speed of ``w`` there (0 in still water). Its draws come from their own
    stream of ``seed``, so the launch, wind and GPS draws of a rollout do not change with F.

    Parameters
    ----------
    grid : Grid
    u, v : ndarray, shape (ny, nx)
        Modelled current, m/s.
    hazard : ndarray of bool, shape (ny, nx)
    error : float
        F in [0, 1].
    seed : int
    beyond : ndarray of bool, shape (ny, nx), optional
        Cells past the open ends of the reach (left out of the RMS).

    Returns
    -------
    u, v : ndarray, shape (ny, nx)
        m/s.
    """
    u, v = grid.check_field(u, "u"), grid.check_field(v, "v")
    if not (np.isfinite(error) and 0.0 <= error <= 1.0):
        raise InvalidInput(f"current_error must be a finite number in [0, 1], got {error}")
    if error == 0:
        return u, v
    factor, scale, du, dv = _error_parts(grid, u, v, hazard, error, seed, beyond)
    return factor * u + scale * du, factor * v + scale * dv


def _error_parts(grid, u, v, hazard, error, seed, beyond):
    """``(1 + s·F, scale, δu, δv)`` of :func:`true_current` (``error`` > 0)."""
    hazard = np.asarray(hazard, bool)
    water = ~hazard if beyond is None else ~hazard & ~np.asarray(beyond, bool)
    rng = np.random.default_rng([int(seed), _CURRENT_STREAM])
    sign = 1.0 if rng.integers(2) else -1.0
    psi = stream_perturbation(grid, hazard, rng, width=channel_width(grid, hazard, water))
    _, (du, dv) = face_velocities(psi, grid.dx, grid.dy)
    rms_w = float(np.sqrt(np.mean(u[water] ** 2 + v[water] ** 2))) if water.any() else 0.0
    rms_d = float(np.sqrt(np.mean(du[water] ** 2 + dv[water] ** 2))) if water.any() else 0.0
    scale = error * rms_w / rms_d if rms_d > 0 else 0.0
    factor = 1.0 + sign * error
    return factor, scale, du, dv


_CURRENT_STREAM = 0x63757272  # "curr": the current error's own seed stream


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


def robustness_margin(
    grid: Grid,
    u: np.ndarray,
    v: np.ndarray,
    policies: Mapping[str, bytes],
    hazard: np.ndarray,
    branches: Mapping[str, np.ndarray],
    config: FleetConfig,
    *,
    beyond: np.ndarray | None = None,
    tolerance: float = MARGIN_TOLERANCE,
    upper: float | None = None,
    tide: TideCurrent | None = None,
) -> Margin:
    """Bisect the worst-case wind speed for the largest at which no controlled drifter beaches.

    Every rollout is ``config`` (seed, fleet, current error, GPS noise, control period,
    actuator response) with ``disturbance="worst"`` and ``b_max`` the speed tried, and stops at
    its first beaching. The search runs on ``[0, upper]`` (default ``ā`` plus the largest
    design ``b̄`` of the policy files) to ``tolerance`` m/s: ``upper`` first (a margin at least
    that is reported ``capped``), then bisection; 0 is tried only if every speed tried beached
    a drifter. About ``1 + log2(upper / tolerance)`` rollouts (8 on the demo).

    Bisection assumes beaching is monotone in the wind speed. The answer is always a bracket
    actually run: no drifter beached at ``margin_m_s`` and one did at ``beached_above_m_s``
    (≤ ``margin_m_s + tolerance``); a speed below the margin that was not tried could still
    beach one if the outcome is not monotone there.
    """
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise InvalidInput(f"tolerance must be a finite number above 0 m/s, got {tolerance}")
    if upper is None:
        design = max(
            OnboardPolicy.decode(f).meta.b_max for data in policies.values() for f in _files(data)
        )
        upper = min(config.a_max + design, LIMITS["b_max"][1])
    if not (np.isfinite(upper) and 0 < upper <= LIMITS["b_max"][1]):
        raise InvalidInput(f"upper must be a finite number in (0, 5] m/s, got {upper}")

    def beached(speed: float) -> int:
        trial = replace(config, disturbance="worst", b_max=float(speed))
        result = _rollout(
            grid, u, v, policies, hazard, branches, trial,
            beyond=beyond, controlled=True, stop_on_beach=True, tide=tide,
        )  # fmt: skip
        return int(result.beached.sum())

    return bisect_margin(beached, upper, tolerance)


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


def _interleave(assignments: Mapping[str, int]) -> list[str]:
    """Spread each path choice's drifters evenly along the launch line."""
    slots = []
    for name, count in assignments.items():
        slots += [((k + 0.5) / count, name) for k in range(int(count))]
    return [name for _, name in sorted(slots)]


class _Disturbance:
    """The wind ``b(t)`` per drifter, ``|b| ≤ b̄``."""

    def __init__(self, config: FleetConfig, grid: Grid, hazard: np.ndarray, rng, n: int) -> None:
        self.kind, self.b_max, self.grid = config.disturbance, config.b_max, grid
        theta = rng.uniform(0, 2 * np.pi, n)
        magnitude = config.b_max * rng.uniform(0.5, 1.0, n)
        self.mean = np.column_stack([np.cos(theta), np.sin(theta)]) * magnitude[:, None]
        self.gust = np.zeros((n, 2))
        self.rng = np.random.default_rng(rng.integers(2**32))
        self.last_t = 0.0
        if self.kind == "worst":
            distance = ndimage.distance_transform_edt(~hazard, sampling=(grid.dy, grid.dx))
            gy, gx = np.gradient(distance, grid.dy, grid.dx)
            norm = np.hypot(gx, gy)
            norm[norm == 0] = 1.0
            self.toward = np.stack([-gx / norm, -gy / norm], axis=-1)

    def __call__(self, pos: np.ndarray, t: float) -> np.ndarray:
        if self.kind == "constant":
            return self.mean
        if self.b_max == 0:  # no wind (and no 0/0 where the worst case has no direction)
            return np.zeros(self.mean.shape)
        if self.kind == "gusty":
            step = t - self.last_t
            if step > 0:
                tau = 60.0
                decay = np.exp(-step / tau)
                spread = 0.5 * self.b_max * np.sqrt(1 - decay**2)
                self.gust = self.gust * decay + self.rng.normal(0, spread, self.gust.shape)
                self.last_t = t
            b = self.mean * 0.5 + self.gust
            norm = np.maximum(np.hypot(b[:, 0], b[:, 1]) / self.b_max, 1.0)
            return b / norm[:, None]
        toward = self.grid.interpolate_stacked(self.toward, pos[:, 0], pos[:, 1])
        tx, ty = toward[:, 0], toward[:, 1]
        norm = np.hypot(tx, ty)
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.b_max * np.column_stack([tx / norm, ty / norm])


def _velocity(grid, flow, pos, thrust, wind, t):
    if isinstance(flow, np.ndarray):  # a steady current, stacked (ny, nx, 2)
        current = grid.interpolate_stacked(flow, pos[:, 0], pos[:, 1])
    else:  # through the tide: w(pos, t)
        current = flow(pos, t)
    return current + thrust + wind(pos, t)


def _rk4(grid, flow, pos, thrust, wind, t, dt):
    k1 = _velocity(grid, flow, pos, thrust, wind, t)
    k2 = _velocity(grid, flow, pos + 0.5 * dt * k1, thrust, wind, t + 0.5 * dt)
    k3 = _velocity(grid, flow, pos + 0.5 * dt * k2, thrust, wind, t + 0.5 * dt)
    k4 = _velocity(grid, flow, pos + dt * k3, thrust, wind, t + dt)
    return pos + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _cells(grid: Grid, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    row, col = grid.fractional_index(pos[:, 0], pos[:, 1])
    with np.errstate(invalid="ignore"):
        return np.rint(row), np.rint(col)


def _lookup(mask: np.ndarray, cells: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    row, col = cells
    ok = np.isfinite(row) & np.isfinite(col)
    ok &= (row >= 0) & (row < mask.shape[0]) & (col >= 0) & (col < mask.shape[1])
    out = np.zeros(row.shape, bool)
    out[ok] = mask[row[ok].astype(int), col[ok].astype(int)]
    return out
