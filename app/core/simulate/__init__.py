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

The package, by concern: :mod:`~app.core.simulate.config` (the fleet's configuration, its
stress limits, results and the current through the tide), :mod:`~app.core.simulate.dynamics`
(wind, RK4 step, launch order and cell tests, shared with the drifter emulator),
:mod:`~app.core.simulate.current` (the simulated "true" current) and
:mod:`~app.core.simulate.margin` (the bisection of :func:`robustness_margin`); the rollout
itself and :func:`robustness_margin`, which runs it, are here. Every name is importable from
``app.core.simulate``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from app.core.errors import InvalidInput
from app.core.grid import Grid
from app.core.onboard import Controller, Mode, OnboardPolicy, clock_kind, select_at
from app.core.policyfile import decode
from app.core.simulate.config import (
    DISTURBANCES,
    LIMITS,
    THROUGH_TIDE_LEAD_S,
    FleetConfig,
    FleetResult,
    TideCurrent,
)
from app.core.simulate.current import (
    channel_width,
    face_velocities,
    stream_perturbation,
    true_current,
)
from app.core.simulate.current import error_parts as _error_parts
from app.core.simulate.dynamics import Disturbance as _Disturbance
from app.core.simulate.dynamics import cells as _cells
from app.core.simulate.dynamics import disturbance, in_mask, interleave_paths, rk4_step
from app.core.simulate.dynamics import interleave as _interleave
from app.core.simulate.dynamics import lookup as _lookup
from app.core.simulate.dynamics import rk4 as _rk4
from app.core.simulate.margin import MARGIN_TOLERANCE, Margin, bisect_margin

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
    world = _world(grid, u, v, policies, hazard, config, beyond=beyond, tide=tide)
    return _rollout(
        grid, world, hazard, branches, config, beyond=beyond, controlled=controlled, tide=tide
    )


@dataclass(frozen=True)
class _World:
    """What every rollout of one fleet setting shares, whatever the wind: the true current
    and each path choice's policies, decoded (the margin's bisection rolls out ~8 times)."""

    flow: np.ndarray | Callable[[np.ndarray, float], np.ndarray]
    onboard: dict[str, OnboardPolicy]  # the policy in force at launch
    sets: dict[str, list[OnboardPolicy]] | None  # every window's, through the tide
    shore: dict[str, np.ndarray]  # each path choice's danger region D (V_shore ≤ shore_s)
    design_b_max: float  # the largest b̄ the policies were solved for


def _world(
    grid: Grid,
    u: np.ndarray,
    v: np.ndarray,
    policies: Mapping[str, bytes],
    hazard: np.ndarray,
    config: FleetConfig,
    *,
    beyond: np.ndarray | None,
    tide: TideCurrent | None,
) -> _World:
    u, v = grid.check_field(u, "u"), grid.check_field(v, "v")
    missing = sorted(set(config.assignments) - set(policies))
    if missing:
        raise InvalidInput(f"no policy file for path choice(s) {missing}")
    sets = None
    if config.through_tide:
        flow, sets = _through_tide(grid, hazard, config, policies, tide, beyond)
        onboard = {name: ps[0] for name, ps in sets.items()}
        shore = {name: ~decode(_files(data)[0]).safe for name, data in policies.items()}
        design = max(p.meta.b_max for ps in sets.values() for p in ps)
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
        design = max(p.meta.b_max for p in onboard.values())
    return _World(flow, onboard, sets, shore, design)


def _rollout(
    grid: Grid,
    world: _World,
    hazard: np.ndarray,
    branches: Mapping[str, np.ndarray],
    config: FleetConfig,
    *,
    beyond: np.ndarray | None,
    controlled: bool,
    stop_on_beach: bool = False,
    tide: TideCurrent | None = None,
) -> FleetResult:
    """:func:`simulate_fleet` in ``world``; ``stop_on_beach`` ends the rollout at the first
    beaching (all :func:`robustness_margin` needs to know)."""
    flow, onboard, sets, shore = world.flow, world.onboard, world.sets, world.shore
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
    world = _world(grid, u, v, policies, hazard, config, beyond=beyond, tide=tide)
    if upper is None:
        upper = min(config.a_max + world.design_b_max, LIMITS["b_max"][1])
    if not (np.isfinite(upper) and 0 < upper <= LIMITS["b_max"][1]):
        raise InvalidInput(f"upper must be a finite number in (0, 5] m/s, got {upper}")

    def beached(speed: float) -> int:
        trial = replace(config, disturbance="worst", b_max=float(speed))
        result = _rollout(
            grid, world, hazard, branches, trial,
            beyond=beyond, controlled=True, stop_on_beach=True, tide=tide,
        )  # fmt: skip
        return int(result.beached.sum())

    return bisect_margin(beached, upper, tolerance)
