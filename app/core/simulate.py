"""Fleet simulator: Monte Carlo rollouts of the on-board controller in a current.

Each drifter follows ``ẋ = w(x) + a + b`` (RK4, vectorized over the fleet) where ``a`` is the
thrust the controller commands (``ā`` along its heading, or nothing when drifting) and ``b``
a wind/disturbance with ``|b| ≤ b̄``. Every ``fix_interval`` seconds each drifter takes a GPS
fix with noise, smooths it with the previous one (the paper's 2-element moving average) and
runs the on-board reference controller (:mod:`app.core.onboard`) on the decoded policy file,
so a simulation exercises exactly what a drifter runs, quantization included. The dynamics
are vectorized over the fleet; the controller runs per drifter per fix, as on board (30
drifters over an hour of river take a few seconds).

A drifter is *beached* when it enters the hazard mask (land, or regions that are shore for
every path choice), and stays there. It has *exited* when it leaves the grid or enters a
cell past the open ends of the reach. The branch it
reached is the last branch region it was in.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from app.core.errors import InvalidInput
from app.core.grid import Grid
from app.core.onboard import Controller, Mode, OnboardPolicy
from app.core.policyfile import decode

__all__ = [
    "DISTURBANCES",
    "FleetConfig",
    "FleetResult",
    "disturbance",
    "in_mask",
    "interleave_paths",
    "rk4_step",
    "simulate_fleet",
]

DISTURBANCES = ("constant", "gusty", "worst")
"""``constant``: a random direction and magnitude in ``[b̄/2, b̄]`` per drifter; ``gusty``:
that mean plus an Ornstein–Uhlenbeck gust (60 s correlation), clipped to ``b̄``; ``worst``:
``b̄`` straight toward the nearest hazard at every instant."""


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
        Thrust of the drifters and bound of the disturbance, m/s.
    disturbance : one of :data:`DISTURBANCES`
    seed : int
        Seeds positions, disturbances and GPS noise; the passive baseline reuses it.
    gps_sigma : float
        Standard deviation of the GPS noise per axis, m.
    fix_interval, dt, max_time : float
        Seconds between fixes, integration step, longest simulated time.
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

    def __post_init__(self) -> None:
        if self.disturbance not in DISTURBANCES:
            raise InvalidInput(
                f"disturbance must be one of {DISTURBANCES}, got {self.disturbance!r}"
            )
        if not self.assignments or any(int(n) < 0 for n in self.assignments.values()):
            raise InvalidInput("assignments must give a non-negative count per path choice")
        if sum(self.assignments.values()) == 0:
            raise InvalidInput("the fleet has no drifter")
        if not (self.a_max > 0 and 0 <= self.b_max):
            raise InvalidInput("a_max must be > 0 m/s and b_max ≥ 0 m/s")
        if not (0 < self.dt <= self.fix_interval <= self.max_time):
            raise InvalidInput("need 0 < dt ≤ fix_interval ≤ max_time (seconds)")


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
        return {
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
) -> FleetResult:
    """Roll the fleet out once.

    Parameters
    ----------
    grid : Grid
    u, v : ndarray, shape (ny, nx)
        Current, m/s.
    policies : mapping of str to bytes
        Path choice → policy file (format v1) the drifters of that choice run.
    hazard : ndarray of bool, shape (ny, nx)
        Cells where a drifter is beached.
    branches : mapping of str to ndarray of bool
        Branch name (equal to a path choice name) → its cells.
    config : FleetConfig
    beyond : ndarray of bool, shape (ny, nx), optional
        Cells past the open ends of the reach: a drifter entering one has exited.
    controlled : bool
        False gives the passive baseline: same seeds, motors never on.
    """
    u, v = grid.check_field(u, "u"), grid.check_field(v, "v")
    missing = sorted(set(config.assignments) - set(policies))
    if missing:
        raise InvalidInput(f"no policy file for path choice(s) {missing}")
    onboard = {name: OnboardPolicy.decode(data) for name, data in policies.items()}
    shore = {name: ~decode(data).safe for name, data in policies.items()}
    paths = _interleave(config.assignments)
    n = len(paths)
    controllers = [Controller(onboard[path]) for path in paths]  # each holds its own bearing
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

    for k in range(n_fix):
        t = k * config.fix_interval
        fix = pos + noise.normal(0.0, config.gps_sigma, pos.shape)
        smoothed = 0.5 * (fix + last_fix) if k else fix
        last_fix = fix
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
            pos = np.where(
                active[:, None], _rk4(grid, u, v, pos, thrust, wind, t + s * dt, dt), pos
            )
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
        if not active.any():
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
    )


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
    return _rk4(grid, u, v, pos, thrust, wind, t, dt)


def in_mask(grid: Grid, mask: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Whether the cell nearest each position (n, 2), metres, is set in ``mask`` (ny, nx);
    False off the grid and for NaN positions."""
    return _lookup(mask, _cells(grid, pos))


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
            self.toward = (-gx / norm, -gy / norm)

    def __call__(self, pos: np.ndarray, t: float) -> np.ndarray:
        if self.kind == "constant":
            return self.mean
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
        tx = self.grid.interpolate(self.toward[0], pos[:, 0], pos[:, 1])
        ty = self.grid.interpolate(self.toward[1], pos[:, 0], pos[:, 1])
        norm = np.hypot(tx, ty)
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.b_max * np.column_stack([tx / norm, ty / norm])


def _velocity(grid, u, v, pos, thrust, wind, t):
    w = np.column_stack(
        [grid.interpolate(u, pos[:, 0], pos[:, 1]), grid.interpolate(v, pos[:, 0], pos[:, 1])]
    )
    return w + thrust + wind(pos, t)


def _rk4(grid, u, v, pos, thrust, wind, t, dt):
    k1 = _velocity(grid, u, v, pos, thrust, wind, t)
    k2 = _velocity(grid, u, v, pos + 0.5 * dt * k1, thrust, wind, t + 0.5 * dt)
    k3 = _velocity(grid, u, v, pos + 0.5 * dt * k2, thrust, wind, t + 0.5 * dt)
    k4 = _velocity(grid, u, v, pos + dt * k3, thrust, wind, t + dt)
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
