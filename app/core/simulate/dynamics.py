"""A drifter's dynamics: the wind ``b(t)``, the RK4 step of ``ẋ = w(x) + a + b``, the launch
order along the line and which cell a position is in; the rollout of :mod:`app.core.simulate`
and the drifter emulator (``app/emulator``) use the same pieces."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from scipy import ndimage

from app.core.grid import Grid
from app.core.simulate.config import FleetConfig

__all__ = [
    "Disturbance",
    "cells",
    "disturbance",
    "in_mask",
    "interleave",
    "interleave_paths",
    "lookup",
    "rk4",
    "rk4_step",
]


# Pieces of the rollout for callers that step drifters themselves, one fix at a time, with
# their own clock and controllers (the drifter emulator, app/emulator): the same dynamics,
# disturbance, launch order and cell tests as simulate_fleet.


def interleave_paths(assignments: Mapping[str, int]) -> list[str]:
    """Path choice per launch slot, each choice's drifters spread evenly along the line
    (the order :func:`simulate_fleet` launches them in)."""
    return interleave(assignments)


def disturbance(
    config: FleetConfig, grid: Grid, hazard: np.ndarray, n: int, rng: np.random.Generator
) -> Callable[[np.ndarray, float], np.ndarray]:
    """The wind of ``config.disturbance`` for ``n`` drifters: ``b(pos, t)``, shape (n, 2), m/s,
    ``|b| ≤ b̄``; ``pos`` has shape (n, 2) in metres and ``t`` is in seconds, non-decreasing.
    Draws its random directions from ``rng``."""
    return Disturbance(config, grid, hazard, rng, n)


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
    return rk4(grid, flow, pos, thrust, wind, t, dt)


def in_mask(grid: Grid, mask: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Whether the cell nearest each position (n, 2), metres, is set in ``mask`` (ny, nx);
    False off the grid and for NaN positions."""
    return lookup(mask, cells(grid, pos))


def interleave(assignments: Mapping[str, int]) -> list[str]:
    """Spread each path choice's drifters evenly along the launch line."""
    slots = []
    for name, count in assignments.items():
        slots += [((k + 0.5) / count, name) for k in range(int(count))]
    return [name for _, name in sorted(slots)]


class Disturbance:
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


def rk4(grid, flow, pos, thrust, wind, t, dt):
    k1 = _velocity(grid, flow, pos, thrust, wind, t)
    k2 = _velocity(grid, flow, pos + 0.5 * dt * k1, thrust, wind, t + 0.5 * dt)
    k3 = _velocity(grid, flow, pos + 0.5 * dt * k2, thrust, wind, t + 0.5 * dt)
    k4 = _velocity(grid, flow, pos + dt * k3, thrust, wind, t + dt)
    return pos + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def cells(grid: Grid, pos: np.ndarray) -> np.ndarray:
    """The flat index (``row * nx + col``) of the cell nearest each position (n, 2), or -1
    off the grid and for NaN positions: computed once per step for every mask looked up."""
    row, col = grid.fractional_index(pos[:, 0], pos[:, 1])
    with np.errstate(invalid="ignore"):
        row, col = np.rint(row), np.rint(col)
        ok = (row >= 0) & (row < grid.ny) & (col >= 0) & (col < grid.nx)  # False for NaN
    return np.where(ok, row * grid.nx + col, -1).astype(np.intp)


def lookup(mask: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """``mask`` (ny, nx) at the :func:`cells` indices; False where the index is -1."""
    return mask.ravel()[np.maximum(cells, 0)] & (cells >= 0)
