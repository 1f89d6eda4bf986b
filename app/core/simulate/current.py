"""The simulated ("true") current of a stressed run: the modelled current off by a seeded
discharge error plus a divergence-free perturbation (``current_error`` in
:mod:`app.core.simulate`)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from app.core.errors import InvalidInput
from app.core.grid import Grid

__all__ = ["channel_width", "error_parts", "face_velocities", "stream_perturbation", "true_current"]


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
    factor, scale, du, dv = error_parts(grid, u, v, hazard, error, seed, beyond)
    return factor * u + scale * du, factor * v + scale * dv


def error_parts(grid, u, v, hazard, error, seed, beyond):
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
