"""Synthetic river currents without a hydrodynamic model: a stream-function solve on the mask.

The depth-averaged current of a channel of uniform depth ``h`` carrying a discharge ``Q`` (m³/s)
is modelled as a 2-D incompressible potential flow. Its stream function ``ψ`` (m²/s) satisfies
Laplace's equation ``∇²ψ = 0`` in water, is constant on each land piece (so no water crosses a
bank), and the difference of ``ψ`` between the two banks of a branch is the discharge per metre
of depth through it, ``Q_branch / h``.

Sign convention: ``u = ∂ψ/∂y``, ``v = −∂ψ/∂x``. Walking from point A to point B, the discharge
per metre of depth crossing the path from the walker's left to right is ``ψ(B) − ψ(A)``; so in a
channel flowing east the northern (left) bank has the larger ``ψ``. A negative discharge (flood
tide) negates ``ψ`` and reverses every velocity.

Discretization (staggered, Arakawa C): ``ψ`` lives on cell corners, shape ``(ny + 1, nx + 1)``;
corner ``[J, I]`` sits at ``x = x0 + (I − ½)·dx``, ``y = y0 + (J − ½)·dy``. Face velocities are
differences of ``ψ`` along the face, so every cell's discrete divergence is exactly zero, and a
face of a land cell has both corners on the land piece, so its normal velocity is exactly zero:
the banks are the rasterized land faces. Minimizing the kinetic energy of the face velocities
under the fixed ``ψ`` values gives the 5-point Laplacian on corners, solved directly with sparse
LU. Cell-centre velocities (what the solvers take) average the two opposite faces.

Which land piece is which bank is told by the caller with one land cell per piece and its ``ψ``
as a fraction of the discharge (see :func:`stream_function_flow`). Land pieces are
8-connected, because a corner touched by two land cells must belong to one piece; so water
cells that touch only diagonally share no face and pass no flow.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.linalg import spsolve

from app.core.errors import InvalidArray, InvalidFlow, InvalidInput
from app.core.reach.problem import parse_spacing

__all__ = ["StreamFlow", "stream_function_flow", "uniform_flow"]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class StreamFlow:
    """A divergence-free current on a grid and the stream function it derives from.

    Attributes
    ----------
    psi : ndarray of float64, shape (ny + 1, nx + 1)
        Stream function on cell corners, m²/s (discharge per metre of depth).
    u, v : ndarray of float64, shape (ny, nx)
        Cell-centre current, m/s; exactly zero on land cells.
    dx, dy : float
        Cell size along x (columns) and y (rows), metres.
    """

    psi: np.ndarray
    u: np.ndarray
    v: np.ndarray
    dx: float
    dy: float

    @classmethod
    def from_psi(cls, psi: np.ndarray, dx: float, dy: float) -> StreamFlow:
        """Derive the cell-centre current from corner values of the stream function."""
        u_face, v_face = _face_velocities(psi, dx, dy)
        u = 0.5 * (u_face[:, :-1] + u_face[:, 1:])
        v = 0.5 * (v_face[:-1, :] + v_face[1:, :])
        return cls(psi, u, v, dx, dy)

    def face_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Normal velocity on cell faces, m/s: ``u_face (ny, nx + 1)``, ``v_face (ny + 1, nx)``.

        ``u_face[j, I]`` crosses the face between cells ``[j, I − 1]`` and ``[j, I]``;
        ``v_face[J, i]`` the face between cells ``[J − 1, i]`` and ``[J, i]``.
        """
        return _face_velocities(self.psi, self.dx, self.dy)

    def scaled(self, factor: float) -> StreamFlow:
        """The same flow pattern carrying ``factor`` times the discharge.

        The solve is linear in the discharge, so a flow built for 1 m³/s serves every tidal
        window: ``unit.scaled(tide.at(t))``.
        """
        factor = float(factor)
        if not math.isfinite(factor):
            raise InvalidFlow(f"scale factor must be finite, got {factor}")
        return StreamFlow(self.psi * factor, self.u * factor, self.v * factor, self.dx, self.dy)


def stream_function_flow(
    water: np.ndarray,
    spacing: float | tuple[float, float],
    discharge: float,
    depth: float,
    banks: Mapping[tuple[int, int], float],
) -> StreamFlow:
    """Potential flow carrying ``discharge`` through the water of a rasterized channel.

    Parameters
    ----------
    water : ndarray of bool, shape (ny, nx)
        True on water cells; everything else is land. Row 0 is the southern-most row.
    spacing : float or (float, float)
        Cell size ``dx`` or ``(dx, dy)``, metres.
    discharge : float
        Volume flux through the channel, m³/s; negative reverses the flow (flood tide).
    depth : float
        Uniform water depth, m. The depth-averaged current is ``discharge / depth`` (m²/s)
        spread over the channel width.
    banks : mapping of (row, col) to float
        For each land piece that touches the domain edge, and optionally for islands: any one
        of its cells ``(row, col)`` and the piece's stream function as a fraction of the
        discharge, ``ψ = fraction · discharge / depth``. Between two pieces the discharge is
        the difference of their fractions. Looking downstream, the right bank is usually 0 and
        the left bank 1; the tongue or island between the two branches of a fork gets the
        share of the right-hand branch. An island not listed floats: its ψ makes the
        circulation around it zero, so the flow splits around it as potential flow does.

    Returns
    -------
    StreamFlow
        Corner stream function and cell-centre current (m/s), zero on land.

    Notes
    -----
    Water enters and leaves only where it touches the edge of the array: give the mask of the
    modelled reach, cut where the channel continues, not one padded with land all round.
    There ψ varies linearly with the distance along the edge between the bank values on
    either side, i.e. the current crosses the edge uniformly.

    Raises
    ------
    InvalidArray
        ``water`` is not a 2-D boolean array of at least 3 × 3 cells with some water.
    InvalidFlow
        ``banks`` names a water cell, a cell off the grid, one piece twice, or misses a land
        piece that touches the domain edge; no land or no water touches the edge, or all the
        edge banks have one fraction (nothing could flow); a number is not finite.
    """
    water = _water_mask(water)
    dx, dy = parse_spacing(spacing)
    q = _finite(discharge, "discharge", "m³/s") / _positive(depth, "depth", "m")
    labels, count = ndimage.label(~water, structure=_EIGHT)
    fraction = _bank_fractions(banks, labels, count)
    corner_label = _corner_labels(labels)
    ring = _perimeter(*water.shape, dx, dy)
    on_edge = np.unique(corner_label[ring[0], ring[1]])
    missing = [int(k) for k in on_edge if k and np.isnan(fraction[k])]
    if missing:
        raise InvalidFlow(
            "every land piece touching the domain edge needs a bank fraction; missing the "
            + ", ".join(_piece_name(labels, k) for k in missing)
        )
    if not (water[0].any() or water[-1].any() or water[:, 0].any() or water[:, -1].any()):
        raise InvalidFlow(
            "water touches no edge of the grid, so no discharge can enter or leave; crop the "
            "mask to the modelled reach so that the channel's inflow and outflow ends reach "
            "the edge"
        )
    edge_fractions = fraction[on_edge[on_edge > 0]]
    if edge_fractions.size and np.ptp(edge_fractions) == 0:
        raise InvalidFlow(
            f"every bank touching the grid edge has the fraction {edge_fractions[0]:g}, so no "
            "discharge crosses the edge; the banks on either side of the inflow need different "
            "fractions (e.g. 0 and 1)"
        )
    psi, fixed = _boundary_values(corner_label, fraction * q, ring)
    return StreamFlow.from_psi(_solve(psi, fixed, corner_label, dx, dy), dx, dy)


def uniform_flow(shape: tuple[int, int], u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant current ``(u, v)`` m/s as two float64 arrays of ``shape`` ``(ny, nx)``."""
    return np.full(shape, _finite(u, "u", "m/s")), np.full(shape, _finite(v, "v", "m/s"))


def _face_velocities(psi: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    # u = ∂ψ/∂y along an x-face, v = −∂ψ/∂x along a y-face.
    return np.diff(psi, axis=0) / dy, -np.diff(psi, axis=1) / dx


def _water_mask(water: np.ndarray) -> np.ndarray:
    water = np.asarray(water)
    if water.ndim != 2 or water.dtype != bool:
        raise InvalidArray(
            f"water must be a 2-D boolean mask (ny, nx), got {water.ndim}-D {water.dtype}"
        )
    if min(water.shape) < 3:
        raise InvalidArray(f"water has shape {water.shape}; the grid needs at least 3 × 3 cells")
    if not water.any():
        raise InvalidArray("water mask has no water cell")
    return water


def _finite(x: float, name: str, unit: str) -> float:
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a number ({unit}), got {x!r}") from None
    if not math.isfinite(value):
        raise InvalidInput(f"{name} must be a finite number ({unit}), got {value}")
    return value


def _positive(x: float, name: str, unit: str) -> float:
    value = _finite(x, name, unit)
    if value <= 0:
        raise InvalidInput(f"{name} must be > 0 {unit}, got {value}")
    return value


def _piece_name(labels: np.ndarray, k: int) -> str:
    row, col = np.argwhere(labels == k)[0]
    return f"land piece containing cell (row {row}, col {col})"


def _bank_fractions(
    banks: Mapping[tuple[int, int], float], labels: np.ndarray, count: int
) -> np.ndarray:
    """ψ fraction per land label (index 0 unused); NaN for floating pieces."""
    fraction = np.full(count + 1, np.nan)
    named: dict[int, tuple[int, int]] = {}
    ny, nx = labels.shape
    for cell, value in banks.items():
        try:
            row, col = (int(c) for c in cell)
        except (TypeError, ValueError):
            raise InvalidFlow(f"bank keys must be (row, col) cells, got {cell!r}") from None
        if not (0 <= row < ny and 0 <= col < nx):
            raise InvalidFlow(f"bank cell (row {row}, col {col}) is outside the {ny} × {nx} grid")
        k = int(labels[row, col])
        if k == 0:
            raise InvalidFlow(f"bank cell (row {row}, col {col}) is water, not land")
        if k in named:
            raise InvalidFlow(
                f"bank cells {named[k]} and {(row, col)} lie on the same land piece; give one"
            )
        named[k] = (row, col)
        fraction[k] = _finite(
            value, f"bank fraction at (row {row}, col {col})", "a share of the discharge"
        )
    return fraction


def _corner_labels(labels: np.ndarray) -> np.ndarray:
    """Land label of each cell corner, 0 where all (up to 4) adjacent cells are water."""
    padded = np.pad(labels, 1)
    # With 8-connected pieces all land cells around a corner share one label, so max picks it.
    return np.maximum.reduce([padded[:-1, :-1], padded[:-1, 1:], padded[1:, :-1], padded[1:, 1:]])


def _perimeter(ny: int, nx: int, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corners ``(rows, cols)`` round the domain edge, anticlockwise from the south-west one.

    ``step[k]`` is the distance in metres from corner ``k`` to corner ``k + 1`` (cyclically).
    """
    rows = np.concatenate([np.zeros(nx, int), np.arange(ny), np.full(nx, ny), np.arange(ny, 0, -1)])
    cols = np.concatenate([np.arange(nx), np.full(ny, nx), np.arange(nx, 0, -1), np.zeros(ny, int)])
    step = np.concatenate([np.full(nx, dx), np.full(ny, dy), np.full(nx, dx), np.full(ny, dy)])
    return rows, cols, step


def _boundary_values(
    corner_label: np.ndarray,
    piece_psi: np.ndarray,
    ring: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Fixed ψ on listed land pieces and on open edge corners; returns ``(psi, fixed)``."""
    psi = np.zeros(corner_label.shape)
    land = corner_label > 0
    fixed = land & ~np.isnan(piece_psi[corner_label])
    psi[fixed] = piece_psi[corner_label[fixed]]

    rows, cols, step = ring
    lab = corner_label[rows, cols]
    banked = np.flatnonzero(lab > 0)
    if banked.size == 0:
        raise InvalidFlow(
            "no land touches the domain edge, so no bank fixes where the discharge flows; "
            "the water mask must be bounded by land except at inflow and outflow edges"
        )
    # Start the ring at a bank corner so every open run has a bank before and after it.
    order = np.roll(np.arange(rows.size), -banked[0])
    rows, cols, lab = rows[order], cols[order], lab[order]
    s = np.concatenate([[0.0], np.cumsum(step[order][:-1])])
    value = psi[rows, cols]
    n = rows.size
    index = np.arange(n)
    # Nearest bank corner before and after each corner along the ring; index n is corner 0 again.
    before = np.maximum.accumulate(np.where(lab > 0, index, 0))
    after = np.minimum.accumulate(np.where(lab > 0, index, n)[::-1])[::-1]
    s_after = np.append(s, step.sum())[after]
    v_after = np.append(value, value[0])[after]
    open_ = lab == 0
    t = (s - s[before])[open_] / (s_after - s[before])[open_]
    psi[rows[open_], cols[open_]] = value[before][open_] + t * (v_after - value[before])[open_]
    fixed[rows[open_], cols[open_]] = True
    return psi, fixed


def _solve(
    psi: np.ndarray, fixed: np.ndarray, corner_label: np.ndarray, dx: float, dy: float
) -> np.ndarray:
    """Fill the free corners of ``psi`` with the minimum-energy (discrete harmonic) values.

    Unknowns are the free water corners and one value per floating land piece; every lattice
    edge ``(a, b)`` adds ``w·(ψ_a − ψ_b)²`` to the energy, ``w = 1/dx²`` along x, ``1/dy²``
    along y.
    """
    free_water = ~fixed & (corner_label == 0)
    floating = np.unique(corner_label[~fixed & (corner_label > 0)])
    var = np.full(psi.shape, -1, dtype=np.int64)
    n_water = int(free_water.sum())
    var[free_water] = np.arange(n_water)
    piece_var = np.full(corner_label.max() + 1, -1, dtype=np.int64)
    piece_var[floating] = n_water + np.arange(floating.size)
    is_floating = ~fixed & (corner_label > 0)
    var[is_floating] = piece_var[corner_label[is_floating]]
    n = n_water + floating.size
    if n == 0:
        return psi

    a = np.concatenate([var[:, :-1].ravel(), var[:-1, :].ravel()])
    b = np.concatenate([var[:, 1:].ravel(), var[1:, :].ravel()])
    pa = np.concatenate([psi[:, :-1].ravel(), psi[:-1, :].ravel()])
    pb = np.concatenate([psi[:, 1:].ravel(), psi[1:, :].ravel()])
    w = np.concatenate([np.full(psi[:, 1:].size, dx**-2), np.full(psi[1:, :].size, dy**-2)])
    keep = ((a >= 0) | (b >= 0)) & (a != b)
    a, b, pa, pb, w = a[keep], b[keep], pa[keep], pb[keep], w[keep]

    both = (a >= 0) & (b >= 0)
    rows = np.concatenate([a[a >= 0], b[b >= 0], a[both], b[both]])
    cols = np.concatenate([a[a >= 0], b[b >= 0], b[both], a[both]])
    vals = np.concatenate([w[a >= 0], w[b >= 0], -w[both], -w[both]])
    matrix = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))
    rhs = np.bincount(a[(a >= 0) & (b < 0)], (w * pb)[(a >= 0) & (b < 0)], minlength=n)
    rhs += np.bincount(b[(b >= 0) & (a < 0)], (w * pa)[(b >= 0) & (a < 0)], minlength=n)

    # Symmetric positive definite; minimum degree on AᵀA+A keeps the fill low on 2-D lattices.
    x = spsolve(matrix, rhs, permc_spec="MMD_AT_PLUS_A")
    out = psi.copy()
    out[free_water] = x[:n_water]
    out[is_floating] = x[var[is_floating]]
    return out
