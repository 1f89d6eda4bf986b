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

The modules, by concern: :mod:`~app.core.flow.streamflow` (the :class:`StreamFlow` result,
face and cell fields, input checks), :mod:`~app.core.flow.depth` (the depth model
:class:`ChannelDepth` and measured depths), :mod:`~app.core.flow.lattice` (bank values and
the sparse solve on the corner lattice); :func:`stream_function_flow` puts them together here,
and every name is importable from ``app.core.flow.synthetic``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy import ndimage

from app.core.checks import parse_spacing
from app.core.errors import InvalidFlow
from app.core.flow.depth import (
    DEPTH_POINT_NEIGHBOURS,
    ChannelDepth,
    channel_depth,
    depth_from_points,
)
from app.core.flow.lattice import (
    bank_fractions,
    boundary_values,
    conveyance_ratios,
    corner_labels,
    perimeter,
    piece_name,
)
from app.core.flow.lattice import solve as _solve  # stream_function_flow has its own solve()
from app.core.flow.streamflow import (
    EIGHT,
    StreamFlow,
    cell_field,
    finite,
    positive,
    water_mask,
)

__all__ = [
    "DEPTH_POINT_NEIGHBOURS",
    "ChannelDepth",
    "StreamFlow",
    "channel_depth",
    "depth_from_points",
    "stream_function_flow",
    "uniform_flow",
]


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
    water = water_mask(water)
    dx, dy = parse_spacing(spacing)
    discharge = finite(discharge, "discharge", "m³/s")
    model = depth.checked() if isinstance(depth, ChannelDepth) else None
    field = None
    if model is not None:
        reference = model.max_depth
    elif np.ndim(depth) == 0:
        reference = positive(depth, "depth", "m")
    else:
        field = cell_field(depth, water, "depth", "m")
        reference = float(field[water].max())
    roughness = (
        cell_field(manning_n, water, "manning_n", "s/m^(1/3)")
        if np.ndim(manning_n)
        else positive(manning_n, "manning_n", "s/m^(1/3)")
    )
    labels, count = ndimage.label(~water, structure=EIGHT)
    fraction = bank_fractions(banks, labels, count)
    corner_label = corner_labels(labels)
    ring = perimeter(*water.shape)
    on_edge = np.unique(corner_label[ring[0], ring[1]])
    missing = [int(k) for k in on_edge if k and np.isnan(fraction[k])]
    if missing:
        raise InvalidFlow(
            "every land piece touching the domain edge needs a bank fraction; missing the "
            + ", ".join(piece_name(labels, k) for k in missing)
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
        kx, ky = conveyance_ratios(h, roughness, water, reference)
        psi, fixed = boundary_values(corner_label, fraction * q, ring, kx, ky, dx, dy)
        psi = _solve(psi, fixed, corner_label, dx, dy, kx, ky)
        return StreamFlow.from_psi(psi, dx, dy, cell_depth, reference)

    if model is not None:
        # The bends' curvature comes from the streamlines of the uniform-depth flow.
        field = channel_depth(water, (dx, dy), solve(1.0, None), model)
    if field is not None:
        field = np.where(water, field, reference)
    return solve(discharge / reference, field)


def uniform_flow(shape: tuple[int, int], u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant current ``(u, v)`` m/s as two float64 arrays of ``shape`` ``(ny, nx)``."""
    return np.full(shape, finite(u, "u", "m/s")), np.full(shape, finite(v, "v", "m/s"))
