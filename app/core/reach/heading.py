"""Optimal heading from a solved MTTR field (paper eq. 8)."""

from __future__ import annotations

import numpy as np

from app.core.checks import parse_spacing

__all__ = ["optimal_heading"]


def optimal_heading(
    V: np.ndarray, spacing: float | tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Unit vector of the optimal control ``a* = −ā ∇V / |∇V|`` (paper eq. 8).

    The gradient uses central differences where both neighbours are finite and one-sided
    differences beside ``inf`` cells, so the heading stays defined up to the edge of the
    reachable set.

    Parameters
    ----------
    V : ndarray of float, shape (ny, nx)
        Minimum time to reach, seconds; ``inf`` where unreachable.
    spacing : float or (float, float)
        ``dx`` or ``(dx, dy)`` in metres.

    Returns
    -------
    hx, hy : ndarray of float64, shape (ny, nx)
        East and north components of the heading. NaN where ``V`` is infinite or its
        gradient vanishes (inside the target); the policy layer decides the fallback.
    """
    V = np.asarray(V, dtype=np.float64)
    dx, dy = parse_spacing(spacing)
    gy = _axis_gradient(V, 0, dy)
    gx = _axis_gradient(V, 1, dx)
    norm = np.hypot(gx, gy)
    defined = np.isfinite(V) & (V > 0) & (norm > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        hx = np.where(defined, -gx / norm, np.nan)
        hy = np.where(defined, -gy / norm, np.nan)
    return hx, hy


def _axis_gradient(V: np.ndarray, axis: int, h: float) -> np.ndarray:
    """dV/d(axis): central where possible, one-sided next to inf cells or the grid edge."""
    pad = np.pad(V, [(1, 1) if a == axis else (0, 0) for a in range(2)], constant_values=np.inf)
    lo = np.take(pad, range(0, V.shape[axis]), axis=axis)
    hi = np.take(pad, range(2, V.shape[axis] + 2), axis=axis)
    lo_ok, hi_ok = np.isfinite(lo), np.isfinite(hi)
    with np.errstate(invalid="ignore"):
        central = (hi - lo) / (2 * h)
        forward = (hi - V) / h
        backward = (V - lo) / h
    g = np.where(lo_ok & hi_ok, central, np.where(hi_ok, forward, np.where(lo_ok, backward, 0.0)))
    return np.where(np.isfinite(g), g, 0.0)
