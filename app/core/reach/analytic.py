"""Exact MTTR to a disk in a uniform current: the reference for tests and benchmarks.

With ``ẋ = w + a``, ``|a| ≤ s`` and ``w`` constant, the positions reachable from ``x`` at time
``T`` form the disk of radius ``sT`` around ``x + wT``. The disk target (centre ``c``, radius
``R``) is reached at time ``T`` iff ``|x − c + wT| ≤ R + sT``, so the MTTR is the smallest
``T ≥ 0`` with ``f(T) = |d + wT| − sT − R ≤ 0``, ``d = x − c``. Squaring gives the quadratic
``(|w|² − s²)T² + 2(d·w − Rs)T + |d|² − R² = 0``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DiskCase", "disk_case", "disk_time_uniform_current", "rectangle_sdf"]


def disk_time_uniform_current(
    x: np.ndarray,
    y: np.ndarray,
    centre: tuple[float, float],
    radius: float,
    speed: float,
    current: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Exact minimum time (s) to reach a disk; ``inf`` where it cannot be reached.

    Parameters
    ----------
    x, y : ndarray
        Positions in metres (any matching shape).
    centre, radius : metres
    speed : m/s, > 0
    current : (wx, wy) m/s, uniform
    """
    dx = np.asarray(x, dtype=np.float64) - centre[0]
    dy = np.asarray(y, dtype=np.float64) - centre[1]
    wx, wy = current
    a = wx * wx + wy * wy - speed * speed
    b = dx * wx + dy * wy - radius * speed  # half the linear coefficient
    c = dx * dx + dy * dy - radius * radius
    T = np.full(np.broadcast(dx, dy).shape, np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        if abs(a) < 1e-12:  # |w| = s: the quadratic degenerates to 2bT + c = 0
            lin = -c / (2 * b)
            T = np.where(b < 0, lin, np.inf)
        else:
            disc = b * b - a * c
            root = np.sqrt(np.maximum(disc, 0.0))
            # Smallest non-negative root of aT² + 2bT + c with f(T) ≤ 0 just after it.
            r1 = (-b - root) / a
            r2 = (-b + root) / a
            lo, hi = np.minimum(r1, r2), np.maximum(r1, r2)
            first = np.where(lo >= 0, lo, hi)
            ok = (disc >= 0) & (first >= 0)
            T = np.where(ok, first, np.inf)
    return np.where(c <= 0, 0.0, T)


class DiskCase:
    """A 1 km square with a 50 m disk target, as used by the tests and ``bench/reach.py``.

    Attributes: ``x``, ``y`` (cell-centre coordinates, shape (n, n)), ``dx``, ``target_sdf``,
    ``u``, ``v``, ``speed``, ``exact``.
    """

    def __init__(
        self,
        n: int,
        current: tuple[float, float],
        *,
        speed: float = 1.0,
        size: float = 1000.0,
        radius: float = 50.0,
        centre: tuple[float, float] | None = None,
    ) -> None:
        self.n = n
        self.dx = size / (n - 1)
        coords = np.linspace(0.0, size, n)
        self.x, self.y = np.meshgrid(coords, coords)  # [row, col] = [y, x]
        if centre is None:
            centre = (size / 2, size / 2)
        self.centre, self.radius, self.speed, self.current = centre, radius, speed, current
        self.target_sdf = np.hypot(self.x - centre[0], self.y - centre[1]) - radius
        self.u = np.full((n, n), float(current[0]))
        self.v = np.full((n, n), float(current[1]))
        self.exact = disk_time_uniform_current(self.x, self.y, centre, radius, speed, current)


def disk_case(name: str, n: int) -> DiskCase:
    """The three analytic cases of issue 2 by name: still, weak, strong current."""
    currents = {"still": (0.0, 0.0), "weak": (0.5, 0.0), "strong": (1.5, 0.0)}
    if name not in currents:
        raise KeyError(f"unknown case {name!r}; choose from {sorted(currents)}")
    return DiskCase(n, currents[name])


def rectangle_sdf(
    x: np.ndarray, y: np.ndarray, x0: float, x1: float, y0: float, y1: float
) -> np.ndarray:
    """Exact signed distance (m, negative inside) to the rectangle ``[x0, x1] × [y0, y1]``: the
    walls of the obstacle reference cases."""
    qx = np.maximum(x0 - x, x - x1)
    qy = np.maximum(y0 - y, y - y1)
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    return outside + np.minimum(np.maximum(qx, qy), 0.0)
