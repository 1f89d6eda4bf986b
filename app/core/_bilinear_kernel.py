"""Compiled bilinear interpolation of stacked cell-centre fields (:meth:`Grid.interpolate_stacked`).

A simulation step interpolates the current and the wind for a few dozen drifters, four times per
RK4 step: as whole-array numpy that is some thirty small array operations per call, almost all
of it overhead (about 110 µs for 30 points). One compiled loop over the points does the same
arithmetic in the same order (8 µs; the simulator's rollouts run about twice as fast).
tests/core/test_grid.py checks it against exact bilinear fields, at the edges and with NaN.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def bilinear_stacked(fields, x, y, origin, slack, out):  # pragma: no cover - compiled
    """``out[p, m]`` = field ``m`` of ``fields`` (ny, nx, k) at ``(x[p], y[p])``, for cell
    centres at ``x0 + i*dx, y0 + j*dy`` (``origin = (x0, y0, dx, dy)``); NaN outside the
    outermost cell centres (beyond ``slack`` cells)."""
    ny, nx, k = fields.shape
    x0, y0, dx, dy = origin
    for p in range(x.size):
        r, c = (y[p] - y0) / dy, (x[p] - x0) / dx
        if not (r >= -slack and r <= ny - 1 + slack and c >= -slack and c <= nx - 1 + slack):
            for m in range(k):
                out[p, m] = math.nan
            continue
        j = min(max(math.floor(r), 0.0), ny - 2.0)
        i = min(max(math.floor(c), 0.0), nx - 2.0)
        fy = r - j
        fx = c - i
        jj, ii = int(j), int(i)
        for m in range(k):
            south = fields[jj, ii, m] * (1.0 - fx) + fields[jj, ii + 1, m] * fx
            north = fields[jj + 1, ii, m] * (1.0 - fx) + fields[jj + 1, ii + 1, m] * fx
            out[p, m] = south * (1.0 - fy) + north * fy
