"""Drift-only velocity estimates: the flow measurements a drifter's track yields.

A drifter's velocity equals the water's only while its motors are off (paper III, IV.A).
Following the paper, positions (projected to a local UTM zone) are smoothed by a 2-element
moving average, ``s_k = (p_k + p_{k+1}) / 2`` at ``τ_k = (t_k + t_{k+1}) / 2``, and velocities
are finite differences of consecutive smoothed positions, ``(s_{k+1} − s_k) / (τ_{k+1} − τ_k)``,
placed at their midpoint. Each estimate therefore uses three consecutive fixes
``p_k, p_{k+1}, p_{k+2}``; it equals ``(p_{k+2} − p_k) / (t_{k+2} − t_k)`` and is exact for a
uniform current.

Only fixes that are drifting *and* whose neighbours in time are drifting are used: a mode
switch happens somewhere between two fixes, so the drift fix next to an actuated one may
already include thrust. Gaps longer than ``max_gap_s`` split a drift run (a difference
across a long gap averages over an unknown path).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pyproj

from app.core.errors import InvalidInput
from app.core.fixes import Fix
from app.core.grid import lonlat_to_xy, utm_epsg_for, xy_to_lonlat
from app.core.onboard.utm import utm_zone
from app.core.track.order import canonical_fixes, epoch_us

__all__ = ["DEFAULT_MAX_GAP_S", "DriftVelocities", "drift_velocities"]

DEFAULT_MAX_GAP_S = 120.0
"""Longest interval between fixes a velocity may span, s (the paper's drifters fix every 2 s)."""


@dataclass(frozen=True, eq=False)
class DriftVelocities:
    """Point velocity measurements of the water, one per usable triple of drift fixes.

    All arrays have shape (m,) and are read-only.

    Attributes
    ----------
    t : ndarray of datetime64[us]
        UTC time of the estimate: the midpoint of the two smoothed positions' times,
        ``(t_k + 2 t_{k+1} + t_{k+2}) / 4`` rounded to the microsecond.
    lat, lon : ndarray of float64
        WGS84 degrees of the midpoint of the two smoothed positions.
    u, v : ndarray of float64
        Velocity along the UTM grid's east and north axes, m/s (grid metres per second).
    u_true, v_true : ndarray of float64
        The same velocity toward true east and true north in ground metres per second:
        ``(u, v)`` rotated by the meridian convergence and divided by the point scale factor
        (about 1° and 0.04 % in a UTM zone). CF's ``eastward/northward_sea_water_velocity``.
    segment : ndarray of int64
        Drift run the estimate comes from, 0, 1, ... in time order.
    fix_index : ndarray of int64
        Position of the middle fix ``p_{k+1}`` in ``canonical_fixes`` order.
    epsg : int or None
        The UTM zone used; None only when there were no fixes to choose it from.
    """

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    u: np.ndarray
    v: np.ndarray
    u_true: np.ndarray
    v_true: np.ndarray
    segment: np.ndarray
    fix_index: np.ndarray
    epsg: int | None

    def __post_init__(self) -> None:
        for name in ("t", "lat", "lon", "u", "v", "u_true", "v_true", "segment", "fix_index"):
            array = np.array(getattr(self, name))
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    def __len__(self) -> int:
        return len(self.t)


def drift_velocities(
    fixes: Iterable[Fix], *, epsg: int | None = None, max_gap_s: float = DEFAULT_MAX_GAP_S
) -> DriftVelocities:
    """Estimate the water velocity from the passive-drift parts of one drifter's track.

    Parameters
    ----------
    fixes : iterable of Fix
        One drifter's fixes, any order, repeats allowed (see ``canonical_fixes``).
    epsg : int, optional
        WGS84 / UTM zone (EPSG 32601–32660, 32701–32760) to difference positions in; default
        the zone of the first fix in time.
    max_gap_s : float
        Longest interval between consecutive fixes inside one drift run, s, > 0.

    Returns
    -------
    DriftVelocities
        In time order. A usable drift run of ``m`` fixes gives ``m − 2`` estimates (fewer if
        three fixes share a time).

    Raises
    ------
    InvalidInput
        A fix is unusable, ``epsg`` is not a UTM zone, or ``max_gap_s`` is not a finite
        positive number of seconds.
    """
    if isinstance(max_gap_s, bool) or not isinstance(max_gap_s, int | float):
        raise InvalidInput(f"max_gap_s must be a number of seconds, got {max_gap_s!r}")
    if not (np.isfinite(max_gap_s) and max_gap_s > 0):
        raise InvalidInput(f"max_gap_s must be a finite number of seconds > 0, got {max_gap_s!r}")
    if epsg is not None:
        utm_zone(epsg)
    ordered = canonical_fixes(fixes)
    if epsg is None and ordered:
        epsg = utm_epsg_for(ordered[0].lon, ordered[0].lat)
    T = epoch_us(ordered)
    runs = _usable_runs(ordered, T, max_gap_s)
    if not runs:
        empty = np.empty(0)
        index = np.empty(0, dtype=np.int64)
        t0 = np.empty(0, dtype="datetime64[us]")
        return DriftVelocities(t0, empty, empty, empty, empty, empty, empty, index, index, epsg)

    lon = np.array([f.lon for f in ordered])
    lat = np.array([f.lat for f in ordered])
    x, y = lonlat_to_xy(lon, lat, epsg)
    parts = [_run_velocities(x, y, T, first, last) for first, last in runs]
    parts = [p for p in parts if len(p[0])]
    t_us, xm, ym, u, v, centre = (np.concatenate(column) for column in zip(*parts, strict=True))
    segment = np.concatenate([np.full(len(p[0]), s, dtype=np.int64) for s, p in enumerate(parts)])
    mid_lon, mid_lat = xy_to_lonlat(xm, ym, epsg)
    u_true, v_true = _true_components(mid_lon, mid_lat, u, v, epsg)
    return DriftVelocities(
        t_us.astype("datetime64[us]"),
        mid_lat,
        mid_lon,
        u,
        v,
        u_true,
        v_true,
        segment,
        centre,
        epsg,
    )


def _usable_runs(ordered: list[Fix], T: np.ndarray, max_gap_s: float) -> list[tuple[int, int]]:
    """Runs of fixes fit for velocity estimates, as ``(first, last)`` inclusive indices.

    A fix is usable if it and its neighbours in time (where present) report ``drift``; a run
    is a maximal sequence of consecutive usable fixes no more than ``max_gap_s`` apart. Only
    runs of at least three fixes (one estimate) are returned.

    Parameters
    ----------
    ordered : list of Fix
        ``canonical_fixes`` order.
    T : ndarray of int64, shape (n,)
        Their times, microseconds (``epoch_us``).
    max_gap_s : float
        Seconds.
    """
    drift = np.array([f.mode == "drift" for f in ordered], dtype=bool)
    usable = drift.copy()
    usable[1:] &= drift[:-1]
    usable[:-1] &= drift[1:]
    linked = usable[:-1] & usable[1:] & (np.diff(T) <= max_gap_s * 1e6)
    runs = []
    first = None
    for k in range(len(ordered)):
        if usable[k] and first is None:
            first = k
        if first is not None and (k == len(ordered) - 1 or not linked[k]):
            if k - first >= 2:
                runs.append((first, k))
            first = None
    return runs


def _run_velocities(x, y, T, first, last):
    """Times (µs), midpoint positions, velocities and middle-fix indices of one run."""
    sl = slice(first, last + 1)
    rel = (T[sl] - T[first]).astype(np.float64)  # exact below 2⁵³ µs (285 years)
    sx, sy = 0.5 * (x[sl][:-1] + x[sl][1:]), 0.5 * (y[sl][:-1] + y[sl][1:])
    tau = 0.5 * (rel[:-1] + rel[1:])
    dtau = np.diff(tau) * 1e-6
    ok = dtau > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.diff(sx) / dtau
        v = np.diff(sy) / dtau
    t_us = T[first] + np.rint(0.5 * (tau[:-1] + tau[1:])).astype(np.int64)
    xm, ym = 0.5 * (sx[:-1] + sx[1:]), 0.5 * (sy[:-1] + sy[1:])
    centre = np.arange(first + 1, last, dtype=np.int64)
    return t_us[ok], xm[ok], ym[ok], u[ok], v[ok], centre[ok]


def _true_components(lon, lat, u, v, epsg):
    """Grid-axis velocity → true east/north ground velocity (meridian convergence, scale)."""
    factors = pyproj.Proj(f"EPSG:{epsg}").get_factors(lon, lat)
    gamma = np.radians(np.asarray(factors.meridian_convergence))
    k = np.asarray(factors.meridional_scale)  # conformal: equal to the parallel scale
    cos, sin = np.cos(gamma), np.sin(gamma)
    return (u * cos + v * sin) / k, (v * cos - u * sin) / k
