"""The stream-function solve on the corner lattice: the conveyance of each face, which land
piece is which bank, the fixed values on banks and open edges, and the sparse minimum-energy
solve for the free corners (:mod:`app.core.flow.synthetic`)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import spsolve

from app.core.errors import InvalidFlow
from app.core.flow.streamflow import face_means, finite

__all__ = [
    "bank_fractions",
    "boundary_values",
    "conveyance_ratios",
    "corner_labels",
    "perimeter",
    "piece_name",
    "solve",
]


def conveyance_ratios(
    depth: np.ndarray, roughness: float | np.ndarray, water: np.ndarray, reference: float
) -> tuple[np.ndarray, np.ndarray]:
    """``K_f / K_ref`` on x-faces and y-faces, ``K = h^{5/3} / n`` and ``K_ref`` that of the
    reference depth and the water's roughest ``n``: exactly 1 everywhere when both are
    uniform, so the uniform case is the plain Laplacian bit for bit."""
    hx, hy = face_means(depth)
    kx, ky = (hx / reference) ** (5 / 3), (hy / reference) ** (5 / 3)
    if np.ndim(roughness):
        n_ref = float(roughness[water].max())
        nx_, ny_ = face_means(np.where(water, roughness, n_ref))
        kx, ky = kx * (n_ref / nx_), ky * (n_ref / ny_)
    return kx, ky


def piece_name(labels: np.ndarray, k: int) -> str:
    row, col = np.argwhere(labels == k)[0]
    return f"land piece containing cell (row {row}, col {col})"


def bank_fractions(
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
        fraction[k] = finite(
            value, f"bank fraction at (row {row}, col {col})", "a share of the discharge"
        )
    return fraction


def corner_labels(labels: np.ndarray) -> np.ndarray:
    """Land label of each cell corner, 0 where all (up to 4) adjacent cells are water."""
    padded = np.pad(labels, 1)
    # With 8-connected pieces all land cells around a corner share one label, so max picks it.
    return np.maximum.reduce([padded[:-1, :-1], padded[:-1, 1:], padded[1:, :-1], padded[1:, 1:]])


def perimeter(ny: int, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(rows, cols)`` round the domain edge, anticlockwise from the south-west one."""
    rows = np.concatenate([np.zeros(nx, int), np.arange(ny), np.full(nx, ny), np.arange(ny, 0, -1)])
    cols = np.concatenate([np.arange(nx), np.full(ny, nx), np.arange(nx, 0, -1), np.zeros(ny, int)])
    return rows, cols


def _perimeter_steps(kx: np.ndarray, ky: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Conveyance crossed from each perimeter corner to the next (cyclically), relative:
    the edge face's length in metres times its ``K_f / K_ref``."""
    return np.concatenate([dx * ky[0], dy * kx[:, -1], dx * ky[-1, ::-1], dy * kx[::-1, 0]])


def boundary_values(
    corner_label: np.ndarray,
    piece_psi: np.ndarray,
    ring: tuple[np.ndarray, np.ndarray],
    kx: np.ndarray,
    ky: np.ndarray,
    dx: float,
    dy: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Fixed ψ on listed land pieces and on open edge corners; returns ``(psi, fixed)``.

    Along an open edge ψ goes from one bank's value to the next in proportion to the
    conveyance crossed (linearly in distance where the depth is uniform)."""
    psi = np.zeros(corner_label.shape)
    land = corner_label > 0
    fixed = land & ~np.isnan(piece_psi[corner_label])
    psi[fixed] = piece_psi[corner_label[fixed]]

    rows, cols = ring
    step = _perimeter_steps(kx, ky, dx, dy)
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


def solve(
    psi: np.ndarray,
    fixed: np.ndarray,
    corner_label: np.ndarray,
    dx: float,
    dy: float,
    kx: np.ndarray,
    ky: np.ndarray,
) -> np.ndarray:
    """Fill the free corners of ``psi`` with the minimum-energy values.

    Unknowns are the free water corners and one value per floating land piece; every lattice
    edge ``(a, b)`` adds ``w·(ψ_a − ψ_b)²`` to the energy, ``w = 1/(dx²·k)`` along x and
    ``1/(dy²·k)`` along y, ``k = K_f / K_ref`` of the cell face the edge lies on (a corner
    edge along x is a y-face, one along y an x-face): ``Σ |q|² / K`` over the faces.
    With ``k = 1`` the energy is the kinetic energy and its minimum discrete harmonic.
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
    w = np.concatenate([(dx**-2 / ky).ravel(), (dy**-2 / kx).ravel()])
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
