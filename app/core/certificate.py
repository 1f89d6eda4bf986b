"""Safety certificate of ``V_shore``: beaching times achieved by admissible push strategies.

``V_shore(x)`` promises that neither the current nor any push of speed ``≤ ā_push`` can put
the drifter on ``T_shore`` sooner than that. Every admissible push strategy, integrated in the
window's current, *achieves* some beaching time ``T_σ(x)``, and the true minimum time is at
most that; so a stored ``V_shore(x) > T_σ(x)`` is a proven over-estimate, found without the
solver that produced ``V_shore``. The certificate integrates, from every safe cell, a family
of such strategies, lowers ``V_shore`` to the best achieved time wherever it is below
(*repair*), and counts what it found. It is a check of necessary conditions: a strategy it
does not try can still beat the stored value, which is why the default solver must pass on its
own (``tests/core/test_certificate.py`` compares it with analytic solutions) and the
certificate is the second, independent line.

Strategies (time-invariant state feedback, each ``|push| = ā_push``):

- toward the nearest bank point, ``−∇d`` of the shore signed distance ``d``;
- along ``−∇V_shore``, the optimal push if ``V_shore`` were right (a wrong ``V_shore`` still
  gives an admissible push);
- a fan of ``BEARINGS`` fixed compass bearings (a steady wind from one side), all of them: on a
  random river a bearing more than 120° from the nearest bank beat the stored value by 3 s
  where the others did not.

Integration: classical RK4 of ``ẋ = w(x) + ā_push·σ(x)`` with ``w`` and ``σ`` interpolated
bilinearly between cell centres (the continuous current the solvers discretize). A step covers
most of the trajectory's *clearance* (its distance to the bank, to the reach's open ends and to
the grid edge, less one cell), at least ``STEP_CELLS`` and at most ``MAX_STEP_CELLS`` cells:
far from anything a trajectory can stop on it strides (a third of the steps of fixed half-cell
ones on the shipped rivers), and no step can jump over land, out of the reach or out of the
grid. A trajectory stops when ``d ≤ 0``
(beached; the crossing time is interpolated within the step), when it leaves the grid or enters
a cell past the reach's open ends (it has left the reach and cannot beach), or when it can no
longer beat the stored value: ``t + d(x)/(max|w| + ā_push) ≥ min(V_shore(x₀), best so far)``
(no path covers the distance ``d`` faster), which bounds the work by the stored values.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit, prange
from scipy import ndimage

__all__ = [
    "BEARINGS",
    "CLEARANCE_FRACTION",
    "MAX_STEP_CELLS",
    "SLACK",
    "STEP_CELLS",
    "STRATEGIES",
    "Certificate",
    "achieved_beaching_times",
    "is_violation",
]

BEARINGS = 8
"""Fixed push bearings tried from every cell, evenly spaced from east."""

STRATEGIES = 2 + BEARINGS
"""Strategies integrated from every cell: toward the bank, down ``V_shore``, the bearings."""

STEP_CELLS = 0.5
"""Shortest RK4 step, in cells covered at the trajectory's own speed: the step within a cell
and a half of the bank, where beaching times are interpolated. Against steps of 0.25 cells the
demo's achieved times moved by at most 0.41 s (1.56 s with steps of one cell), inside
:data:`SLACK`."""

MAX_STEP_CELLS = 3.0
"""Longest RK4 step, in cells.

Against fixed steps of 0.25 cells, the best time over the strategies of the cells beached
within 300 s moved by 1.2 s at the 99.9th percentile with these strides on the demo's ebb
policy of the side branch (1.1 s with fixed half-cell steps), 1.6 s (0.6 s) on the oxbow's ebb
policy of the north branch, for 0.32 and 0.30 of the RK4 steps; no stride made a time lower by
more than 3.2 s (4.9 s with half-cell steps). The few larger differences, tens of seconds with
any step, are trajectories grazing a bank tip, where the step decides which side they pass."""

CLEARANCE_FRACTION = 0.9
"""A step covers at most this fraction of the clearance less one cell: the cell is the slack of
the interpolated distance, the fraction that of the RK4 stages' speeds against the first's."""


SLACK = (0.005, 1.0)
"""``(relative, seconds)``: a stored value counts as a violation when it exceeds an achieved
time by more than this (integration and crossing-interpolation error of the trajectories, well
below it); every lower achieved time is repaired, however small the excess."""


@dataclass(frozen=True)
class Certificate:
    """What the certificate found on one policy's ``V_shore``, before repair.

    Attributes
    ----------
    cells_checked : int
        Safe cells in the reach from which the strategies were integrated.
    violations : int
        Cells whose stored ``V_shore`` exceeded an achieved beaching time by more than
        :data:`SLACK`: the solver over-estimated there.
    repaired_cells : int
        Cells lowered to an achieved time (every excess, including those within the slack).
    worst_excess_s : float
        Largest ``V_shore − achieved`` over the grid, seconds (0 when none).
    beachable_outside_danger : int
        Cells from which a strategy beaches the drifter within ``shore_s`` but that the
        unrepaired ``V_shore`` left outside the danger region ``D`` (and outside ``L``): where
        the controller would not have switched the motors on.
    strategies : int
        Strategies integrated from each cell.
    push_m_s : float
        Push speed of the strategies, m/s: ``ā_push`` plus the mission's model error.
    seconds : float
        Wall time of the integration.
    """

    cells_checked: int
    violations: int
    repaired_cells: int
    worst_excess_s: float
    beachable_outside_danger: int
    strategies: int
    push_m_s: float
    seconds: float

    @property
    def ok(self) -> bool:
        """The solver's ``V_shore`` passed: no violation, no beachable cell outside ``D``."""
        return self.violations == 0 and self.beachable_outside_danger == 0

    def summary(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "cells_checked": self.cells_checked,
            "violations_before_repair": self.violations,
            "repaired_cells": self.repaired_cells,
            "worst_excess_s": self.worst_excess_s,
            "beachable_outside_danger": self.beachable_outside_danger,
            "strategies": self.strategies,
            "push_m_s": self.push_m_s,
            "slack": {"relative": SLACK[0], "seconds": SLACK[1]},
            "seconds": self.seconds,
        }


def achieved_beaching_times(
    V_shore: np.ndarray,
    shore_sdf: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    a_push: float,
    spacing: tuple[float, float],
    *,
    horizon: float,
    exited: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Best beaching time achieved from each cell, where it beats the stored ``V_shore``.

    Parameters
    ----------
    V_shore : ndarray of float, shape (ny, nx)
        Stored values to check, seconds; also the push direction of one strategy.
    shore_sdf : ndarray of float, shape (ny, nx)
        Signed distance to ``T_shore``, metres, ``≤ 0`` inside.
    u, v : ndarray of float, shape (ny, nx)
        East and north current, m/s.
    a_push : float
        Push speed, m/s.
    spacing : (float, float)
        ``(dx, dy)``, metres.
    horizon : float
        Seconds beyond which nothing is integrated.
    exited : ndarray of bool, shape (ny, nx)
        Cells past the reach's open ends: a trajectory entering one has left the reach.

    Returns
    -------
    achieved : ndarray of float64, shape (ny, nx)
        The smallest achieved beaching time, seconds, where it is below
        ``min(V_shore, horizon)``; ``inf`` elsewhere (and on ``T_shore`` and ``exited``).
    seconds : float
        Wall time of the integration.
    """
    start = time.perf_counter()
    dx, dy = spacing
    V = np.asarray(V_shore, np.float64)
    sdf = np.clip(np.asarray(shore_sdf, np.float64), -1e30, 1e30)
    towards_bank = _unit_field(-sdf, dx, dy)
    descent = _unit_field(-np.where(np.isfinite(V), V, np.nan), dx, dy)
    fields = np.stack([towards_bank, descent])  # (2 strategies, 2 components, ny, nx)
    angles = 2.0 * math.pi * np.arange(BEARINGS) / BEARINGS
    bearings = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    ui = np.asarray(u, np.float64) / dx  # cells per second
    vi = np.asarray(v, np.float64) / dy
    wmax = float(np.sqrt(u * u + v * v).max())
    exited = np.asarray(exited, np.bool_)
    clearance = _clearance(sdf, exited, dx, dy) / max(dx, dy)  # cells
    achieved = _integrate(
        V, sdf, clearance, ui, vi, fields, bearings, exited, dx, dy,
        float(a_push), float(horizon), 1.0 / (wmax + a_push),
    )  # fmt: skip
    return achieved, time.perf_counter() - start


def _clearance(sdf: np.ndarray, exited: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest place a trajectory stops: the bank
    (``sdf``), a cell past the reach's open ends, the grid's edge (its outer cell centres)."""
    ny, nx = sdf.shape
    rows, cols = np.arange(ny), np.arange(nx)
    edge = np.minimum.outer(
        np.minimum(rows, ny - 1 - rows) * dy, np.minimum(cols, nx - 1 - cols) * dx
    )
    out = np.minimum(sdf, edge)
    if exited.any():
        out = np.minimum(out, ndimage.distance_transform_edt(~exited, sampling=(dy, dx)))
    return out


def _unit_field(f: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Unit vectors of ``∇f`` (shape ``(2, ny, nx)``: east, north); 0 where it has none."""
    gy, gx = np.gradient(f, dy, dx)
    norm = np.hypot(gx, gy)
    ok = np.isfinite(norm) & (norm > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.stack([np.where(ok, gx / norm, 0.0), np.where(ok, gy / norm, 0.0)])


@njit(cache=True, inline="always")
def _cell(fx, fy, ny, nx):
    """Bilinear weights at fractional index ``(fx, fy) = (col, row)``, clamped to the grid."""
    i = min(max(math.floor(fx), 0), nx - 2)
    j = min(max(math.floor(fy), 0), ny - 2)
    return i, j, min(max(fx - i, 0.0), 1.0), min(max(fy - j, 0.0), 1.0)


@njit(cache=True, inline="always")
def _lerp(a, i, j, tx, ty):
    top = a[j + 1, i] + tx * (a[j + 1, i + 1] - a[j + 1, i])
    bottom = a[j, i] + tx * (a[j, i + 1] - a[j, i])
    return bottom + ty * (top - bottom)


@njit(cache=True, inline="always")
def _rate(fx, fy, ui, vi, fields, s, bx, by, apx, apy, ny, nx):
    """``ẋ`` in cells per second under strategy ``s`` (< 2: a field; else bearing ``bx, by``)."""
    i, j, tx, ty = _cell(fx, fy, ny, nx)
    wx = _lerp(ui, i, j, tx, ty)
    wy = _lerp(vi, i, j, tx, ty)
    if s < 2:
        px = _lerp(fields[s, 0], i, j, tx, ty)
        py = _lerp(fields[s, 1], i, j, tx, ty)
        n = math.sqrt(px * px + py * py)
        if n > 1e-12:
            px /= n
            py /= n
        else:
            px = py = 0.0
    else:
        px, py = bx, by
    return wx + apx * px, wy + apy * py


LANES = 64
"""Interleaved shares of the cells, so that threads get like amounts of work whatever the
river's shape (rows of the grid hold very different numbers of safe cells)."""


@njit(cache=True, inline="always")
def _stride(clearance):
    """RK4 step in cells at a point ``clearance`` cells from where a trajectory stops."""
    return min(max(CLEARANCE_FRACTION * (clearance - 1.0), STEP_CELLS), MAX_STEP_CELLS)


@njit(cache=True, parallel=True)
def _integrate(V, sdf, clearance, ui, vi, fields, bearings, exited, dx, dy, a_push, horizon,
               inv_fast):  # fmt: skip
    ny, nx = V.shape
    out = np.full((ny, nx), np.inf)
    apx, apy = a_push / dx, a_push / dy
    n_strategies = 2 + bearings.shape[0]
    cells = np.flatnonzero((sdf > 0.0) & ~exited)
    for lane in prange(LANES):
        for k in range(lane, cells.size, LANES):
            j, i = divmod(cells[k], nx)
            best = min(V[j, i], horizon)
            for s in range(n_strategies):
                bx = by = 0.0
                if s >= 2:
                    bx, by = bearings[s - 2, 0], bearings[s - 2, 1]
                fx, fy, t, d, c = float(i), float(j), 0.0, sdf[j, i], clearance[j, i]
                while t + d * inv_fast < best:
                    k1x, k1y = _rate(fx, fy, ui, vi, fields, s, bx, by, apx, apy, ny, nx)
                    dt = _stride(c) / (abs(k1x) + abs(k1y) + 1e-9)
                    k2x, k2y = _rate(fx + 0.5 * dt * k1x, fy + 0.5 * dt * k1y, ui, vi,
                                     fields, s, bx, by, apx, apy, ny, nx)  # fmt: skip
                    k3x, k3y = _rate(fx + 0.5 * dt * k2x, fy + 0.5 * dt * k2y, ui, vi,
                                     fields, s, bx, by, apx, apy, ny, nx)  # fmt: skip
                    k4x, k4y = _rate(fx + dt * k3x, fy + dt * k3y, ui, vi,
                                     fields, s, bx, by, apx, apy, ny, nx)  # fmt: skip
                    fx += dt * (k1x + 2.0 * k2x + 2.0 * k3x + k4x) / 6.0
                    fy += dt * (k1y + 2.0 * k2y + 2.0 * k3y + k4y) / 6.0
                    if fx < 0.0 or fy < 0.0 or fx > nx - 1.0 or fy > ny - 1.0:
                        break  # left the grid
                    if exited[int(fy + 0.5), int(fx + 0.5)]:
                        break  # left the reach
                    ci, cj, tx, ty = _cell(fx, fy, ny, nx)
                    d_new = _lerp(sdf, ci, cj, tx, ty)
                    c = _lerp(clearance, ci, cj, tx, ty)
                    if d_new <= 0.0:
                        hit = t + dt * d / (d - d_new)
                        if hit < best:
                            best = hit
                        break
                    t += dt
                    d = d_new
            if best < min(V[j, i], horizon):
                out[j, i] = best
    return out


def is_violation(V_shore: np.ndarray, achieved: np.ndarray) -> np.ndarray:
    """Where a stored value exceeds an achieved beaching time by more than :data:`SLACK`."""
    relative, seconds = SLACK
    with np.errstate(invalid="ignore"):
        return V_shore - achieved > relative * achieved + seconds
