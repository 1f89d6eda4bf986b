"""Synthetic river currents without a hydrodynamic model: a stream-function solve on the mask.

The depth-averaged current of a channel carrying a discharge ``Q`` (m³/s) is modelled as a 2-D
steady flow whose unit discharge ``q = (u·h, v·h)`` (m²/s, ``h`` the depth) has a stream
function ``Ψ``: ``q = (∂Ψ/∂y, −∂Ψ/∂x)``, so ``∇·q = 0`` (mass is conserved over any depth).
``Ψ`` is constant on each land piece (no water crosses a bank), and the difference of ``Ψ``
between the two banks of a branch is the discharge through it, ``Q_branch``.

Conveyance weighting. Of all such ``q`` the solve takes the one minimising ``Σ |q|² / K``,
``K = h^{5/3} / n`` the Manning conveyance (``n`` Manning's roughness): the linearised
friction balance ``q = −K ∇φ`` of a river whose slope drives it against bed friction, i.e.
``∇·(∇Ψ / K) = 0``. In a straight channel of cross-section ``h(y)`` under one slope it gives
``q ∝ K``, so the velocity ``q / h ∝ h^{2/3} / n``: Manning's profile, fastest where the water
is deepest. With uniform depth and roughness ``K`` is constant and the solve is Laplace's
equation ``∇²Ψ = 0``: potential flow, which is fastest at the *inner* bank of a bend; a depth
model (:class:`ChannelDepth`) that puts the deep water toward the outer bank moves the current
there.

The stored ``psi`` is ``Ψ / h_ref``, the discharge per metre of the reference depth ``h_ref``
(the uniform depth, or the greatest water depth of a depth field), so a uniform-depth flow is
exactly the potential flow of ``Q / h`` that this module computed before depth fields existed.

Sign convention: ``u = ∂ψ/∂y``, ``v = −∂ψ/∂x`` (times ``h_ref / h``). Walking from point A to
point B, the discharge crossing the path from the walker's left to right is
``h_ref·(ψ(B) − ψ(A))``; so in a channel flowing east the northern (left) bank has the larger
``ψ``. A negative discharge (flood tide) negates ``ψ`` and reverses every velocity.

Discretization (staggered, Arakawa C): ``ψ`` lives on cell corners, shape ``(ny + 1, nx + 1)``;
corner ``[J, I]`` sits at ``x = x0 + (I − ½)·dx``, ``y = y0 + (J − ½)·dy``. Face discharges
are differences of ``ψ`` along the face, so every cell's discrete divergence of the discharge
is exactly zero, and a face of a land cell has both corners on the land piece, so its normal
discharge is exactly zero: the banks are the rasterized land faces. A face's depth is the mean
of its two cells' depths (its one cell's on the grid edge), its conveyance ``K_f = h_f^{5/3} /
n_f`` likewise. Minimizing ``Σ (Δψ)² / K_f`` over the faces under the fixed ``ψ`` values gives
the 5-point operator weighted by ``1 / K_f`` on corners, solved directly with sparse LU. Face
velocities are the face discharges over the face depth; cell-centre velocities (what the
solvers take) are the mean discharge of the two opposite faces over the cell's depth.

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
from scipy.spatial import cKDTree

from app.core.checks import parse_spacing
from app.core.errors import InvalidArray, InvalidFlow, InvalidInput

__all__ = [
    "DEPTH_POINT_NEIGHBOURS",
    "ChannelDepth",
    "StreamFlow",
    "channel_depth",
    "depth_from_points",
    "stream_function_flow",
    "uniform_flow",
]

_EIGHT = np.ones((3, 3), dtype=bool)
DEPTH_POINT_NEIGHBOURS = 8
"""Measured depth points each cell's depth is interpolated from (inverse distance squared)."""


@dataclass(frozen=True)
class StreamFlow:
    """A current on a grid whose discharge is divergence-free, and its stream function.

    Attributes
    ----------
    psi : ndarray of float64, shape (ny + 1, nx + 1)
        Stream function on cell corners, m²/s per metre of ``reference_depth`` (with uniform
        depth: the discharge per metre of depth).
    u, v : ndarray of float64, shape (ny, nx)
        Cell-centre current, m/s; exactly zero on land cells.
    dx, dy : float
        Cell size along x (columns) and y (rows), metres.
    depth : ndarray of float64, shape (ny, nx), or None
        Water depth per cell, m, ``reference_depth`` on land; None: uniform
        ``reference_depth`` (the flow was given no depth field).
    reference_depth : float
        ``h_ref``, m: the unit discharge is ``h_ref`` times the differences of ``psi``.
    """

    psi: np.ndarray
    u: np.ndarray
    v: np.ndarray
    dx: float
    dy: float
    depth: np.ndarray | None = None
    reference_depth: float = 1.0

    @classmethod
    def from_psi(
        cls,
        psi: np.ndarray,
        dx: float,
        dy: float,
        depth: np.ndarray | None = None,
        reference_depth: float = 1.0,
    ) -> StreamFlow:
        """Derive the cell-centre current from corner values of the stream function.

        With ``depth`` (cells, m; ``reference_depth`` on land) the velocity is the discharge
        over the depth; without, the depth is uniform and ``u = ∂ψ/∂y``, ``v = −∂ψ/∂x``.
        """
        qx, qy = _face_psi_differences(psi, dx, dy)
        u = 0.5 * (qx[:, :-1] + qx[:, 1:])
        v = 0.5 * (qy[:-1, :] + qy[1:, :])
        if depth is not None:
            ratio = reference_depth / depth
            u, v = u * ratio, v * ratio
        return cls(psi, u, v, dx, dy, depth, reference_depth)

    def face_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        """Normal velocity on cell faces, m/s: ``u_face (ny, nx + 1)``, ``v_face (ny + 1, nx)``.

        ``u_face[j, I]`` crosses the face between cells ``[j, I − 1]`` and ``[j, I]``;
        ``v_face[J, i]`` the face between cells ``[J − 1, i]`` and ``[J, i]``.
        """
        qx, qy = _face_psi_differences(self.psi, self.dx, self.dy)
        if self.depth is None:
            return qx, qy
        hx, hy = _face_means(self.depth)
        return qx * (self.reference_depth / hx), qy * (self.reference_depth / hy)

    def face_discharges(self) -> tuple[np.ndarray, np.ndarray]:
        """Normal unit discharge on cell faces, m²/s (velocity times depth), shaped and
        indexed as :meth:`face_velocities`; its discrete divergence is zero in every cell."""
        qx, qy = _face_psi_differences(self.psi, self.dx, self.dy)
        return qx * self.reference_depth, qy * self.reference_depth

    def scaled(self, factor: float) -> StreamFlow:
        """The same flow pattern carrying ``factor`` times the discharge.

        The solve is linear in the discharge, so a flow built for 1 m³/s serves every tidal
        window: ``unit.scaled(tide.at(t))``.
        """
        factor = float(factor)
        if not math.isfinite(factor):
            raise InvalidFlow(f"scale factor must be finite, got {factor}")
        return StreamFlow(
            self.psi * factor,
            self.u * factor,
            self.v * factor,
            self.dx,
            self.dy,
            self.depth,
            self.reference_depth,
        )


@dataclass(frozen=True)
class ChannelDepth:
    """Depth model of a river channel: a parabolic cross-section between the banks whose
    deepest point (the thalweg) moves toward the outer bank of bends.

    For each water cell, with ``d₁`` its distance to the nearest bank, ``d₂`` to the nearest
    land of another piece (the bank across the channel, or the island or tongue between two
    branches), both less half a cell (bank faces lie half a cell from land-cell centres):

    - local width ``W = d₁ + d₂`` and position across it ``p ∈ [0, 1]`` from the inner bank of
      the bend (``p = d₁ / W`` when the nearest bank is the inner one, ``1 − d₁ / W`` when it
      is the outer one);
    - the bend's curvature ``κ`` (1/m): that of the streamlines of the uniform-depth potential
      flow on the same mask, smoothed over half the median channel width; the inner bank is
      the one on the side toward which the streamlines turn;
    - thalweg position ``p₀ = (1 + s) / 2`` with the shift ``s = min(SHIFT_MAX,
      bend_shift · W · |κ|)`` (``W · |κ|`` is width over radius of curvature; ``s = 0`` in a
      straight reach, where the section is symmetric);
    - depth ``h = bank_depth + (max_depth − bank_depth) · (1 − ((p − p₀) / L)²)`` with
      ``L = p₀`` on the inner side (``p < p₀``) and ``1 − p₀`` on the outer: two half
      parabolas, ``bank_depth`` at both banks and ``max_depth`` at the thalweg.

    Open ends of the grid are not banks (the channel is continued straight past them). The
    discharge through each branch is still set by the bank fractions; the depth decides only
    how it spreads across the section. Parameters (m, m, dimensionless): ``0 < bank_depth ≤
    max_depth``, ``bend_shift ≥ 0`` (0: symmetric sections everywhere).
    """

    max_depth: float
    bank_depth: float
    bend_shift: float = 1.0

    SHIFT_MAX = 0.8
    """Largest thalweg shift, as a fraction of the half-width: the thalweg stays at least a
    tenth of the width from the outer bank."""

    def checked(self) -> ChannelDepth:
        """This model with its numbers validated (InvalidFlow naming the field)."""
        max_depth = _flow_number(self.max_depth, "max_depth", "m")
        bank_depth = _flow_number(self.bank_depth, "bank_depth", "m")
        bend_shift = _flow_number(self.bend_shift, "bend_shift", "(dimensionless)")
        if max_depth <= 0:
            raise InvalidFlow(f"max_depth must be > 0 m, got {max_depth}")
        if not 0 < bank_depth <= max_depth:
            raise InvalidFlow(
                f"bank_depth must be > 0 m and at most the thalweg depth max_depth "
                f"({max_depth:g} m), got {bank_depth}"
            )
        if bend_shift < 0:
            raise InvalidFlow(f"bend_shift must be ≥ 0, got {bend_shift}")
        return ChannelDepth(max_depth, bank_depth, bend_shift)


def stream_function_flow(
    water: np.ndarray,
    spacing: float | tuple[float, float],
    discharge: float,
    depth: float | np.ndarray | ChannelDepth,
    banks: Mapping[tuple[int, int], float],
    *,
    manning_n: float | np.ndarray = 1.0,
) -> StreamFlow:
    """Flow carrying ``discharge`` through the water of a rasterized channel, spread across
    each section by the Manning conveyance ``h^{5/3} / n`` (potential flow at uniform depth).

    Parameters
    ----------
    water : ndarray of bool, shape (ny, nx)
        True on water cells; everything else is land. Row 0 is the southern-most row.
    spacing : float or (float, float)
        Cell size ``dx`` or ``(dx, dy)``, metres.
    discharge : float
        Volume flux through the channel, m³/s; negative reverses the flow (flood tide).
    depth : float, ndarray of float (ny, nx) or ChannelDepth
        Water depth, m: uniform (the depth-averaged current is ``discharge / depth`` m²/s
        spread over the channel width as potential flow), per cell (values on land are
        ignored; every water cell needs a finite depth > 0), or a depth model computed on
        ``water`` (:func:`channel_depth`).
    banks : mapping of (row, col) to float
        For each land piece that touches the domain edge, and optionally for islands: any one
        of its cells ``(row, col)`` and the piece's stream function as a fraction of the
        discharge, ``Ψ = fraction · discharge``. Between two pieces the discharge is the
        difference of their fractions. Looking downstream, the right bank is usually 0 and
        the left bank 1; the tongue or island between the two branches of a fork gets the
        share of the right-hand branch. An island not listed floats: its ψ makes the
        circulation of ``q / K`` around it zero, so the flow splits around it as the
        conveyance-weighted flow does.
    manning_n : float or ndarray of float (ny, nx)
        Manning's roughness, s/m^{1/3}, finite and > 0 on water. A uniform value cancels (the
        bank fractions fix the discharge); a field makes rough water carry less.

    Returns
    -------
    StreamFlow
        Corner stream function and cell-centre current (m/s), zero on land; with a depth
        field or model, its ``depth`` per cell.

    Notes
    -----
    Water enters and leaves only where it touches the edge of the array: give the mask of the
    modelled reach, cut where the channel continues, not one padded with land all round.
    There ψ varies along the edge between the bank values on either side in proportion to
    the conveyance crossed, i.e. the unit discharge crossing the edge is proportional to
    ``K`` (uniform with uniform depth, Manning's profile otherwise).

    Raises
    ------
    InvalidArray
        ``water`` is not a 2-D boolean array of at least 3 × 3 cells with some water.
    InvalidFlow
        ``banks`` names a water cell, a cell off the grid, one piece twice, or misses a land
        piece that touches the domain edge; no land or no water touches the edge, or all the
        edge banks have one fraction (nothing could flow); a depth or roughness field has the
        wrong shape or a water cell without a finite value > 0; a depth model's parameter is
        out of range.
    InvalidInput
        A number is not finite, or a uniform depth or roughness is not > 0.
    """
    water = _water_mask(water)
    dx, dy = parse_spacing(spacing)
    discharge = _finite(discharge, "discharge", "m³/s")
    model = depth.checked() if isinstance(depth, ChannelDepth) else None
    field = None
    if model is not None:
        reference = model.max_depth
    elif np.ndim(depth) == 0:
        reference = _positive(depth, "depth", "m")
    else:
        field = _cell_field(depth, water, "depth", "m")
        reference = float(field[water].max())
    roughness = (
        _cell_field(manning_n, water, "manning_n", "s/m^(1/3)")
        if np.ndim(manning_n)
        else _positive(manning_n, "manning_n", "s/m^(1/3)")
    )
    labels, count = ndimage.label(~water, structure=_EIGHT)
    fraction = _bank_fractions(banks, labels, count)
    corner_label = _corner_labels(labels)
    ring = _perimeter(*water.shape)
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

    def solve(q: float, cell_depth: np.ndarray | None) -> StreamFlow:
        """The flow of ``q`` m²/s per metre of the reference depth over ``cell_depth``."""
        h = np.full(water.shape, reference) if cell_depth is None else cell_depth
        kx, ky = _conveyance_ratios(h, roughness, water, reference)
        psi, fixed = _boundary_values(corner_label, fraction * q, ring, kx, ky, dx, dy)
        psi = _solve(psi, fixed, corner_label, dx, dy, kx, ky)
        return StreamFlow.from_psi(psi, dx, dy, cell_depth, reference)

    if model is not None:
        # The bends' curvature comes from the streamlines of the uniform-depth flow.
        field = channel_depth(water, (dx, dy), solve(1.0, None), model)
    if field is not None:
        field = np.where(water, field, reference)
    return solve(discharge / reference, field)


def channel_depth(
    water: np.ndarray,
    spacing: float | tuple[float, float],
    potential: StreamFlow,
    model: ChannelDepth,
) -> np.ndarray:
    """Depth per cell (m, NaN on land) of :class:`ChannelDepth` on a water mask.

    ``potential`` is a uniform-depth flow on ``water`` (any non-zero discharge, either sign):
    its streamlines give the bends' curvature and which bank is the outer one.
    """
    water = _water_mask(water)
    model = model.checked()
    dx, dy = parse_spacing(spacing)
    cell = min(dx, dy)
    d1, d2, toward = _bank_distances(water, dx, dy)
    d1 = np.maximum(d1 - 0.5 * cell, 0.0)
    d2 = np.maximum(d2 - 0.5 * cell, 0.0)
    width = d1 + d2
    near = np.divide(d1, width, out=np.full(water.shape, 0.5), where=width > 0)

    # Unit tangent of the potential flow, lightly smoothed (the staircase banks), and the
    # signed curvature of its streamlines (> 0 turning left): κ = (t·∇t)·n, n = (−t_y, t_x).
    tx = _smooth(potential.u, water, 1.0, 1.0)
    ty = _smooth(potential.v, water, 1.0, 1.0)
    speed = np.hypot(tx, ty)
    valid = water & (speed > 0)
    tx = np.divide(tx, speed, out=np.zeros_like(tx), where=speed > 0)
    ty = np.divide(ty, speed, out=np.zeros_like(ty), where=speed > 0)
    dtx_dy, dtx_dx = np.gradient(tx, dy, dx)
    dty_dy, dty_dx = np.gradient(ty, dy, dx)
    kappa = tx * (tx * dty_dx + ty * dty_dy) - ty * (tx * dtx_dx + ty * dtx_dy)
    sigma = 0.25 * float(np.median(width[water])) if valid.any() else 0.0
    sigma = max(sigma, cell)
    kappa = _smooth(np.where(valid, kappa, 0.0), valid, sigma / dy, sigma / dx)

    # The nearest bank is the inner one when it lies on the side the streamlines turn to.
    inner = (toward[0] * -ty + toward[1] * tx) * kappa > 0
    p = np.where(inner, near, 1.0 - near)
    shift = np.minimum(ChannelDepth.SHIFT_MAX, model.bend_shift * width * np.abs(kappa))
    p0 = 0.5 * (1.0 + shift)
    half = np.where(p < p0, p0, 1.0 - p0)
    profile = 1.0 - ((p - p0) / half) ** 2
    depth = model.bank_depth + (model.max_depth - model.bank_depth) * np.clip(profile, 0, 1)
    return np.where(water, depth, np.nan)


def depth_from_points(
    water: np.ndarray,
    spacing: float | tuple[float, float],
    rows: np.ndarray,
    cols: np.ndarray,
    depths: np.ndarray,
    *,
    neighbours: int = DEPTH_POINT_NEIGHBOURS,
) -> np.ndarray:
    """Depth per cell (m, NaN on land) interpolated from measured points.

    Points are at fractional cell indices ``(rows, cols)`` (cell centre ``[j, i]`` is ``(j,
    i)``), each with a depth > 0 m; a cell takes the inverse-distance-squared mean of its
    ``neighbours`` nearest points (distances in metres), so the field is the measured depth
    at a point's own position and stays between the smallest and largest point depth. The
    distance is straight, over land too: points on one side of an island inform the other.
    """
    water = _water_mask(water)
    dx, dy = parse_spacing(spacing)
    ny, nx = water.shape
    rows = np.asarray(rows, dtype=float).ravel()
    cols = np.asarray(cols, dtype=float).ravel()
    depths = np.asarray(depths, dtype=float).ravel()
    if not rows.size or rows.shape != cols.shape or rows.shape != depths.shape:
        raise InvalidFlow(
            f"depth points need as many rows, cols and depths, at least one; got {rows.size}, "
            f"{cols.size} and {depths.size}"
        )
    for k in range(rows.size):
        if not (math.isfinite(depths[k]) and depths[k] > 0):
            raise InvalidFlow(
                f"depth point {k}: depth must be a finite number > 0 m, got {depths[k]}"
            )
        if not (-0.5 <= rows[k] <= ny - 0.5 and -0.5 <= cols[k] <= nx - 0.5):
            raise InvalidFlow(
                f"depth point {k} at (row {rows[k]:.1f}, col {cols[k]:.1f}) is off the "
                f"{ny} × {nx} grid of the modelled reach"
            )
    tree = cKDTree(np.column_stack([rows * dy, cols * dx]))
    j, i = np.nonzero(water)
    k = min(int(neighbours), rows.size)
    dist, index = tree.query(np.column_stack([j * dy, i * dx]), k=k)
    dist, index = dist.reshape(j.size, k), index.reshape(j.size, k)
    weight = 1.0 / np.maximum(dist, 1e-9 * min(dx, dy)) ** 2
    out = np.full(water.shape, np.nan)
    out[j, i] = np.sum(weight * depths[index], axis=1) / np.sum(weight, axis=1)
    return out


def _bank_distances(
    water: np.ndarray, dx: float, dy: float
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Per cell: distance (m) to the nearest land cell's centre, to the nearest land cell of
    another land piece, and the vector (x, y in metres) toward the first.

    The mask is continued straight past the grid's edges (edge values repeated) far enough
    that the open ends do not count as banks.
    """
    sampling = (dy, dx)
    first = ndimage.distance_transform_edt(np.pad(water, 1, mode="edge"), sampling=sampling)
    pad = int(np.ceil(first.max() / min(dx, dy))) + 2
    wide = np.pad(water, pad, mode="edge")
    inside = (slice(pad, pad + water.shape[0]), slice(pad, pad + water.shape[1]))
    labels, _ = ndimage.label(~wide, structure=_EIGHT)
    d1, (rows, cols) = ndimage.distance_transform_edt(wide, sampling=sampling, return_indices=True)
    nearest = labels[rows, cols]
    d2 = d1.copy()
    for k in np.unique(nearest[inside][water]):
        others = ~wide & (labels != k)
        if others.any():
            here = nearest == k
            d2[here] = ndimage.distance_transform_edt(~others, sampling=sampling)[here]
    j, i = np.mgrid[0 : wide.shape[0], 0 : wide.shape[1]]
    toward = ((cols - i)[inside] * dx, (rows - j)[inside] * dy)
    return d1[inside], d2[inside], toward


def _smooth(f: np.ndarray, weight: np.ndarray, sigma_rows: float, sigma_cols: float) -> np.ndarray:
    """Gaussian average of ``f`` over the cells where ``weight`` is true (normalized)."""
    w = weight.astype(float)
    num = ndimage.gaussian_filter(np.where(weight, f, 0.0), (sigma_rows, sigma_cols))
    den = ndimage.gaussian_filter(w, (sigma_rows, sigma_cols))
    return np.divide(num, den, out=np.zeros_like(num), where=den > 1e-9)


def _flow_number(x: float, name: str, unit: str) -> float:
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise InvalidFlow(f"{name} must be a number {unit}, got {x!r}") from None
    if not math.isfinite(value):
        raise InvalidFlow(f"{name} must be a finite number {unit}, got {value}")
    return value


def _cell_field(values: np.ndarray, water: np.ndarray, name: str, unit: str) -> np.ndarray:
    """A per-cell array, checked finite and > 0 on every water cell."""
    try:
        field = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise InvalidFlow(f"{name} must be an array of numbers ({unit})") from None
    if field.shape != water.shape:
        raise InvalidFlow(f"{name} has shape {field.shape}; the water mask has {water.shape}")
    bad = water & ~(np.isfinite(field) & (field > 0))
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InvalidFlow(
            f"{name} must be a finite number > 0 {unit} on every water cell; {int(bad.sum())} "
            f"are not, e.g. {field[row, col]} at (row {row}, col {col})"
        )
    return field


def _face_means(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the two cells of each face (``(ny, nx + 1)`` x-faces, ``(ny + 1, nx)``
    y-faces); a face on the grid edge takes its one cell's value."""
    fx = np.concatenate([cells[:, :1], 0.5 * (cells[:, :-1] + cells[:, 1:]), cells[:, -1:]], 1)
    fy = np.concatenate([cells[:1], 0.5 * (cells[:-1] + cells[1:]), cells[-1:]], 0)
    return fx, fy


def _conveyance_ratios(
    depth: np.ndarray, roughness: float | np.ndarray, water: np.ndarray, reference: float
) -> tuple[np.ndarray, np.ndarray]:
    """``K_f / K_ref`` on x-faces and y-faces, ``K = h^{5/3} / n`` and ``K_ref`` that of the
    reference depth and the water's roughest ``n``: exactly 1 everywhere when both are
    uniform, so the uniform case is the plain Laplacian bit for bit."""
    hx, hy = _face_means(depth)
    kx, ky = (hx / reference) ** (5 / 3), (hy / reference) ** (5 / 3)
    if np.ndim(roughness):
        n_ref = float(roughness[water].max())
        nx_, ny_ = _face_means(np.where(water, roughness, n_ref))
        kx, ky = kx * (n_ref / nx_), ky * (n_ref / ny_)
    return kx, ky


def uniform_flow(shape: tuple[int, int], u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant current ``(u, v)`` m/s as two float64 arrays of ``shape`` ``(ny, nx)``."""
    return np.full(shape, _finite(u, "u", "m/s")), np.full(shape, _finite(v, "v", "m/s"))


def _face_psi_differences(psi: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    # ∂ψ/∂y along an x-face, −∂ψ/∂x along a y-face: the velocity at the reference depth.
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


def _perimeter(ny: int, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(rows, cols)`` round the domain edge, anticlockwise from the south-west one."""
    rows = np.concatenate([np.zeros(nx, int), np.arange(ny), np.full(nx, ny), np.arange(ny, 0, -1)])
    cols = np.concatenate([np.arange(nx), np.full(ny, nx), np.arange(nx, 0, -1), np.zeros(ny, int)])
    return rows, cols


def _perimeter_steps(kx: np.ndarray, ky: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Conveyance crossed from each perimeter corner to the next (cyclically), relative:
    the edge face's length in metres times its ``K_f / K_ref``."""
    return np.concatenate([dx * ky[0], dy * kx[:, -1], dx * ky[-1, ::-1], dy * kx[::-1, 0]])


def _boundary_values(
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


def _solve(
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
