"""Compiled narrow-band kernel of the level-set MTTR solver (see :mod:`.levelset`).

Level-set values live in arrays padded with ``GHOST`` cells on every side, indexed
``[row, col] = [y, x]`` like the rest of ``app.core``. The ghost cells hold the upper clip
level, the never-reached level, for all time: the caller fills them once and nothing here
writes them (a path that leaves the grid has left the problem, see :mod:`.levelset`). The
grid is cut into tiles of ``TILE_ROWS × TILE_COLS`` cells. A tile is *active* when one of
its cells fell by more than the stall threshold (``stall_rate·dt``) at the last step outside
the tails into which the scheme rounds the clip's kinks (:data:`TAIL_FRACTION`), and
*fixed* once all its cells sit at the lower clip level or their obstacle floor, which they
never leave (rates are never positive). Each step computes the tiles a stencil of which
holds a cell that moved: the active ones and their four neighbours where the motion came
within the three cells a stencil reaches of the common edge (:func:`band_tiles`), fixed ones
left out. A cell none of whose stencil moved keeps its rate, so the band skips what the
scheme would leave unchanged, apart from falls below the stall threshold, the same creeps
the global stall rule ignores (:data:`.levelset.STALL_FRACTION`). That drops the stalled
flanks of a strong current's cone and the wisps the scheme smears ahead of the front, which
a band of non-flat tiles (an earlier rule) kept computing; listing all eight neighbours of
an active tile (the rule before this one) computed 17–26 % more cell-stages on the disk
cases for the same errors. The first step's band comes from the tiles' flatness
(:func:`initial_activity`).

Values, rates and the current are ``float32`` (``F``): it doubles the SIMD width and halves
the memory traffic, which measured 1.7–1.8× faster per cell on the disk cases, and the
scheme's own error (1e-4–1e-3 s on them) is far above what the rounding costs: one unit in
the last place of the clip level (2e-6 m at β = 30 m) is 2e-6 s at 1 m/s. Every literal in
the hot functions is a ``float32`` so that numba does not promote the arithmetic to
``float64``; crossing times are interpolated and stored in ``float64``.

The column loops are branch-free so LLVM vectorizes them: ``error_model="numpy"`` drops the
zero-division branch, indices are unsigned (no wraparound select), float extrema, which
numba does not vectorize, are replaced by integer maxima and an or-reduction of bits, and
the crossing times are a select rather than a conditional store. The parallel passes are
not cached themselves: a cached parfor pulled into another cached function crashed on reload
(numba 0.68); they are compiled into ``advance``, which is cached.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = [
    "GHOST",
    "NOT_REACHED",
    "TILE_COLS",
    "TILE_ROWS",
    "advance",
    "band_tiles",
    "initial_activity",
    "snap_levels",
    "tile_states",
]

GHOST = 3
"""Ghost cells per side: the WENO5 stencil reaches three cells along each axis."""

TILE_ROWS, TILE_COLS = 4, 16
"""Tile shape in cells. Rows of 16: LLVM vectorizes the column loop 16 ``float32`` lanes wide
where the CPU has AVX-512 (this machine's), and a row of 8 then ran wholly in the scalar
remainder loop: a dense rate pass took 25–37 ns per cell on one thread with rows of 8 and
5.4 ns with rows of 16 (2026-12-21). With AVX2 a row is two vectors."""

EPS_WENO = 1e-6
"""Jiang–Peng smoothness regularizer; derivatives of a signed distance are O(1)."""

SNAP = 1e-7
"""Values within this fraction of the clip range of a clip level are set to it: the scheme
leaves geometrically decaying wisps ahead of and behind the band (1e-5 m, 1e-9 m, … each few
cells on), which would otherwise keep tiles from ever being flat. Larger fractions cut the
band further but hold wisps at the upper level until they jump past it, which sets off a
slow numerical creep along the flanks of a strong current's cone (and delays the stall)."""

TAIL_FRACTION = 0.2
"""The outer fraction of each clip level's range, ``φ < (1 − f)·low`` and ``φ > (1 − f)·high``,
where falls are the clip's tails rather than the front. Over a long run the scheme rounds the
clip's kinks into tails that approach the levels over 8–10 cells on each side: across the
slow front of the 0.5 m/s disk case at 401² after 700 s, 45 cells were moving, 24 of them
between the levels' straight parts, and computing the tails was a third of the band's work.

- Behind the front (lower tail) a fall does not count at all. Those cells are reached
  already and their values are far below zero, so leaving them a while short of ``low`` does
  not move the crossings ahead (they also never make their tile fixed: it simply drops out).
- Ahead of the front (upper tail) a fall lists the neighbouring tile across an edge it comes
  near, as other motion does, but only from a tile that also moved outside the tails
  (:func:`band_tiles`), and it alone does not keep its own tile in the band. A tile ahead is
  thus computed from the step the front's tile beside it moves. Counting upper-tail falls
  nowhere (as behind) left tiles ahead of diagonal fronts out of the band until the motion
  came within a stencil of them, their values stale: at 101² with β = 18 cells the
  arrivals along the diagonals came up to 0.08 s late, and widening the band from 12 to
  18 cells then moved the result more, not less
  (``test_narrow_band_clipping_barely_moves_the_result`` fails).

On the disk cases at 401² (2026-12-22) the rule cut the cell-stages by 20 / 20 / 26 %
(still / weak / strong) for mean errors 1.06 / 1.08 / 1.00× as large; counting neither
tail cut 32–34 % for the late diagonal arrivals above; behind only, 14–16 %. Fractions of 0.3
and 0.4 (neither tail counted) multiplied the still-water and weak-current errors by 9–15
and 32–39. The fraction is of each level, not of the range, so values near zero always
count, however shallow the target."""

_1, _2, _3 = np.uint64(1), np.uint64(2), np.uint64(3)  # unsigned stencil offsets

NOT_REACHED = -1.0
"""Crossing time held by cells not reached yet (the kernel assumes finite numbers)."""

F = np.float32
"""Precision of the level set (see the module docstring)."""

FLAT_SLOPE2 = F(1e-30)
"""``|p̄|²`` below which ``_llf_rate`` takes the slope as zero (float32's normal range ends at
1.2e-38)."""

LOW, HIGH, MIXED = 0, 1, 2  # tile states: all −β, all +β, anything else

MOVED, NEAR_TOP, NEAR_BOTTOM, NEAR_WEST, NEAR_EAST = 1, 2, 4, 8, 16
"""Bits of a tile's activity: a cell of it moved outside the clip's tails, and one moved
outside the lower tail within ``GHOST`` cells of its top (first rows), bottom, west (first
columns) or east edge, where the stencils of the neighbouring tile reach it
(:data:`TAIL_FRACTION`)."""

EVERYWHERE = MOVED | NEAR_TOP | NEAR_BOTTOM | NEAR_WEST | NEAR_EAST

_FELL, _FELL_CORE, _FELL_WEST, _FELL_EAST, _ASTIR = (np.int32(1 << b) for b in range(5))
"""Bits :func:`_combine_pass` or-s over a tile's cells (one integer or-reduction vectorizes,
five counts cost it 1.6 ns per cell): a fall outside the lower tail, one outside both tails,
one in the first or last ``GHOST`` columns, and a cell neither at ``low`` nor on its floor."""


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _weno_correction(a, b, c, d, eps):
    """Jiang–Peng Φ^WENO(a, b, c, d) of second differences (SIAM J. Sci. Comput. 2000).

    The weights ``αk = γk / (ε + ISk)²`` are normalized with a single division. Φ is linear
    in the differences and the weights are ratios of products of four ``(ε + ISk)²``, so
    undivided differences with ``ε·h²`` give Φ times ``h``.
    """
    is0 = F(13.0) * (a - b) * (a - b) + F(3.0) * (a - F(3.0) * b) * (a - F(3.0) * b)
    is1 = F(13.0) * (b - c) * (b - c) + F(3.0) * (b + c) * (b + c)
    is2 = F(13.0) * (c - d) * (c - d) + F(3.0) * (F(3.0) * c - d) * (F(3.0) * c - d)
    e0 = eps + is0
    e1 = eps + is1
    e2 = eps + is2
    q0, q1, q2 = e0 * e0, e1 * e1, e2 * e2
    q12, q1x3 = q1 * q2, F(3.0) * q1
    inv = F(1.0) / (q12 + q0 * (F(6.0) * q2 + q1x3))
    w0 = q12 * inv
    w2 = q0 * q1x3 * inv
    return w0 * (a - F(2.0) * b + c) * (F(1.0) / F(3.0)) + (w2 - F(0.5)) * (b - F(2.0) * c + d) * (
        F(1.0) / F(6.0)
    )


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _weno_pair(fm3, fm2, fm1, f0, fp1, fp2, fp3, inv_h):
    """Left- and right-biased fifth-order derivatives at the centre of seven samples.

    The differences stay undivided up to the end (see :func:`_weno_correction`): ten
    multiplications fewer per cell and axis.
    """
    central = (-(fm1 - fm2) + F(7.0) * (f0 - fm1) + F(7.0) * (fp1 - f0) - (fp2 - fp1)) * (
        F(1.0) / F(12.0)
    )
    sm2 = fm1 - F(2.0) * fm2 + fm3
    sm1 = f0 - F(2.0) * fm1 + fm2
    s0 = fp1 - F(2.0) * f0 + fm1
    sp1 = fp2 - F(2.0) * fp1 + f0
    sp2 = fp3 - F(2.0) * fp2 + fp1
    eps = F(EPS_WENO) / (inv_h * inv_h)  # ε·h², hoisted out of the loops
    minus = central - _weno_correction(sm2, sm1, s0, sp1, eps)
    plus = central + _weno_correction(sp2, sp1, s0, sm1, eps)
    return minus * inv_h, plus * inv_h


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _llf_rate(pxm, pxp, pym, pyp, speed, wx, wy, inv_hx, inv_hy):
    """``(−max(0, Ĥ), αx/hx + αy/hy)`` from the one-sided derivatives of one cell.

    ``Ĥ`` is the local Lax–Friedrichs flux of ``H(p) = s|p| − w·p`` (Osher & Shu 1991):
    ``Ĥ = H(p̄) − αx (px⁺ − px⁻)/2 − αy (py⁺ − py⁻)/2`` with ``αx ≥ |∂H/∂px|`` over the
    local box of one-sided derivatives, bounded in closed form (a square root and a division
    per cell, against eight for the exact box maximum) and never above ``s + |wx|``.
    """
    px = F(0.5) * (pxm + pxp)
    py = F(0.5) * (pym + pyp)
    norm2 = px * px + py * py
    norm = math.sqrt(norm2)
    ham = speed * norm - wx * px - wy * py
    # ∂H/∂p = s·p/|p| − w. Over the box of one-sided derivatives, whose half-diagonal is at
    # most d = (|Δpx| + |Δpy|)/2 from p̄, the unit vector p/|p| moves by at most 2d/|p̄|.
    # A slope whose square is below float32's normal range counts as none: flushed to zero
    # (fastmath), it made 0·∞ in 1/|p̄|.
    flat = norm2 < FLAT_SLOPE2
    inv = F(0.0) if flat else F(1.0) / max(norm, F(1e-15))
    spread = speed * min(abs(pxp - pxm) + abs(pyp - pym), F(2.0) * norm) * inv
    spread = F(2.0) * speed if flat else spread
    alpha_x = min(abs(speed * px * inv - wx) + spread, speed + abs(wx))
    alpha_y = min(abs(speed * py * inv - wy) + spread, speed + abs(wy))
    ham -= F(0.5) * (alpha_x * (pxp - pxm) + alpha_y * (pyp - pym))
    # φ_τ = −max(0, Ĥ): the reached set never shrinks (paper eq. 9).
    return -max(ham, F(0.0)), alpha_x * inv_hx + alpha_y * inv_hy


@njit(cache=True)
def snap_levels(low, high):
    """Values below the first or above the second are set to ``low`` / ``high``."""
    return low + SNAP * (high - low), high - SNAP * (high - low)


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _slopes(P, i, j, weno, inv_hx, inv_hy):
    """``(pxm, pxp, pym, pyp)``: one-sided derivatives at the padded (unsigned) index."""
    f0 = P[i, j]
    if weno:
        pxm, pxp = _weno_pair(
            P[i, j - _3], P[i, j - _2], P[i, j - _1], f0,
            P[i, j + _1], P[i, j + _2], P[i, j + _3], inv_hx,
        )  # fmt: skip
        pym, pyp = _weno_pair(
            P[i - _3, j], P[i - _2, j], P[i - _1, j], f0,
            P[i + _1, j], P[i + _2, j], P[i + _3, j], inv_hy,
        )  # fmt: skip
    else:
        pxm, pxp = (f0 - P[i, j - _1]) * inv_hx, (P[i, j + _1] - f0) * inv_hx
        pym, pyp = (f0 - P[i - _1, j]) * inv_hy, (P[i + _1, j] - f0) * inv_hy
    return pxm, pxp, pym, pyp


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _edge_slope(pt, b, wn, speed, out):
    """``(q, leaves)``: the slope across a grid edge that minimizes ``H`` at a cell on it.

    The ghost beyond the edge holds the never-reached level, so the one-sided slope toward
    it is unbounded and, by Godunov's rule, the slope ``q`` across the edge ranges over the
    half-line from the inward one-sided slope ``b`` away from the ghost: ``q ≤ b`` on a low
    edge (``out = −1``: column or row 0), ``q ≥ b`` on a high one (``out = 1``). The flux
    takes the minimum over it of ``H(pt, q) = s|(pt, q)| − wt·pt − wn·q``, which drops
    exactly the controls that would leave the grid: it is the state-constrained
    Hamiltonian, the push then spent on holding against ``wn`` and moving along the edge.
    ``leaves`` when every control leaves the grid (``out·wn ≥ s``): the minimum is −∞ and
    the cell never moves.
    """
    if out * wn >= speed:
        return b, True
    if out * wn <= -speed:  # H is monotone in q: the minimum is at the half-line's end
        return b, False
    free = wn * abs(pt) / math.sqrt(speed * speed - wn * wn)  # minimizer over all q
    return (min(free, b) if out < 0 else max(free, b)), False


@njit(cache=True, fastmath=True, error_model="numpy")
def _corner_rate(bx, out_x, by, out_y, speed, wx, wy, inv_hx, inv_hy):
    """:func:`_edge_rates` at a grid corner: ``H`` minimized over both edges' half-lines."""
    lx, ly = max(out_x * wx, 0.0), max(out_y * wy, 0.0)  # the current's outward part
    if lx * lx + ly * ly >= speed * speed:
        return 0.0, 0.0  # every control leaves the grid
    if wx * wx + wy * wy < speed * speed and out_x * bx <= 0.0 and out_y * by <= 0.0:
        # The slope 0 is admitted, where H ≥ 0 takes its minimum 0: no motion. The CFL sum
        # stays the bound of |∂Ĥ/∂b|, which a small change of the slopes can bring in.
        return 0.0, (speed + abs(wx)) * inv_hx + (speed + abs(wy)) * inv_hy
    # Otherwise H, convex without a stationary point in the quadrant, is least on one of
    # its two sides.
    qy, _ = _edge_slope(bx, by, wy, speed, out_y)
    qx, _ = _edge_slope(by, bx, wx, speed, out_x)
    side_x = speed * math.sqrt(bx * bx + qy * qy) - wx * bx - wy * qy
    side_y = speed * math.sqrt(qx * qx + by * by) - wx * qx - wy * by
    if side_x <= side_y:
        qx = bx
    else:
        qy = by
    return _llf_rate(qx, qx, qy, qy, speed, wx, wy, inv_hx, inv_hy)


@njit(cache=True, fastmath=True, error_model="numpy")
def _edge_rates(P, R, Q, U, V, r0, r1, c0, c1, ny, nx, speed, weno, inv_hx, inv_hy):
    """Rates and CFL sums of the tile's cells on the grid edge, the ghost slope left out.

    Along an edge the normal slope is :func:`_edge_slope`'s and the tangential pair goes
    through the Lax–Friedrichs flux as inside; with the ghost's jump in the flux instead,
    ``|p̄|`` would be all normal slope and a front could not run along the edge (measured:
    the edge row arrived up to eight cell crossings late in a current along it). The flux
    stays monotone: it does not increase with a forward inward slope nor decrease with a
    backward one (the half-line grows or shrinks with it), and the tangential dissipation
    bounds ``|∂Ĥ/∂pt|`` at the minimizing ``q`` as inside.
    """
    for r in range(r0, r1):
        out_y = -1 if r == 0 else (1 if r == ny - 1 else 0)
        for c in range(c0, c1):
            out_x = -1 if c == 0 else (1 if c == nx - 1 else 0)
            if out_x == 0 and out_y == 0:
                continue
            i, j = np.uint64(r + GHOST), np.uint64(c + GHOST)
            pxm, pxp, pym, pyp = _slopes(P, i, j, weno, inv_hx, inv_hy)
            wx, wy = U[r, c], V[r, c]
            bx = pxp if out_x < 0 else pxm  # the inward one-sided slopes
            by = pyp if out_y < 0 else pym
            leaves = False
            if out_x != 0 and out_y != 0:
                rate, asum = _corner_rate(bx, out_x, by, out_y, speed, wx, wy, inv_hx, inv_hy)
            elif out_y != 0:
                q, leaves = _edge_slope(0.5 * (pxm + pxp), by, wy, speed, out_y)
                rate, asum = _llf_rate(pxm, pxp, q, q, speed, wx, wy, inv_hx, inv_hy)
            else:
                q, leaves = _edge_slope(0.5 * (pym + pyp), bx, wx, speed, out_x)
                rate, asum = _llf_rate(q, q, pym, pyp, speed, wx, wy, inv_hx, inv_hy)
            if leaves:  # every push leaves the grid: no motion, whatever φ
                rate, asum = 0.0, 0.0
            R[i, j] = rate
            Q[i, j] = asum


@njit(cache=True, inline="always")
def _tile_box(tile, ntx, ny, nx):
    """``(r0, c0, r1, c1)``: the rows and columns of a tile, cut at the grid's edge."""
    r0 = (tile // ntx) * TILE_ROWS
    c0 = (tile % ntx) * TILE_COLS
    return r0, c0, min(r0 + TILE_ROWS, ny), min(c0 + TILE_COLS, nx)


@njit(cache=True)
def _padded_block(P, tile, ntx, ny, nx):
    """The view of a tile's cells in the padded array ``P``."""
    r0, c0, r1, c1 = _tile_box(tile, ntx, ny, nx)
    return P[r0 + GHOST : r1 + GHOST, c0 + GHOST : c1 + GHOST]


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _tile_rates(P, R, Q, U, V, tile, ntx, ny, nx, speed, weno, inv_hx, inv_hy):
    """``R = −max(0, Ĥ)`` and ``Q`` the CFL sum on one tile's cells (see :func:`_rate_pass`)."""
    r0, c0, r1, c1 = _tile_box(tile, ntx, ny, nx)
    for r in range(r0, r1):
        # Unsigned indices: numba adds a wraparound select to every signed index, which
        # keeps LLVM from vectorizing the column loop. All offsets stay non-negative.
        i, ri = np.uint64(r + GHOST), np.uint64(r)
        for c in range(c0, c1):
            j, cj = np.uint64(c + GHOST), np.uint64(c)
            pxm, pxp, pym, pyp = _slopes(P, i, j, weno, inv_hx, inv_hy)
            rate, asum = _llf_rate(pxm, pxp, pym, pyp, speed, U[ri, cj], V[ri, cj], inv_hx, inv_hy)
            R[i, j] = rate
            Q[i, j] = asum
    if r0 == 0 or c0 == 0 or r1 == ny or c1 == nx:
        _edge_rates(P, R, Q, U, V, r0, r1, c0, c1, ny, nx, speed, weno, inv_hx, inv_hy)


@njit(cache=False, parallel=True, fastmath=True, error_model="numpy")
def _rate_pass(P, R, Q, Qbits, U, V, tiles, n_tiles, ntx, ny, nx, hx, hy, speed, weno, alpha_bits):
    """``R = −max(0, Ĥ)`` on the listed tiles; ``alpha_bits`` gets each tile's CFL sum.

    The column loop is branch-free so that it vectorizes; flat cells cost as much as others.
    Tiles on the grid edge then redo their edge cells (:func:`_edge_rates`).
    The CFL sums go to the scratch ``Q`` and are reduced through ``Qbits``, its int32 view:
    the bit patterns of non-negative floats sort like the numbers, and integer maxima
    vectorize (float ones do not, in numba). ``alpha_bits`` is likewise the int32 view of
    the per-tile maxima. Views are made by the caller: numba's parfors lose a view taken
    inside them.
    """
    inv_hx, inv_hy = F(1.0 / hx), F(1.0 / hy)
    for k in prange(n_tiles):
        tile = tiles[k]
        _tile_rates(P, R, Q, U, V, tile, ntx, ny, nx, F(speed), weno, inv_hx, inv_hy)
        r0, c0, r1, c1 = _tile_box(tile, ntx, ny, nx)
        bits = 0
        for r in range(r0, r1):
            i = np.uint64(r + GHOST)
            for c in range(c0, c1):
                bits = max(bits, Qbits[i, np.uint64(c + GHOST)])
        alpha_bits[k] = bits


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _stage_value(old, uk, rate, floor, has_floor, ri, cj, levels):
    """``old + weight·(uk − old + h·rate)`` clipped to the levels and raised to the floor."""
    weight, h, low, high = levels[0], levels[1], levels[2], levels[3]
    new = min(max(old + weight * (uk - old + h * rate), low), high)
    return max(new, floor[ri, cj]) if has_floor else new


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _snapped(new, floor, has_floor, ri, cj, levels):
    """``new`` snapped to a clip level within :data:`SNAP` of it, the floor snapped alike."""
    low, high, snap_low, snap_high = levels[2], levels[3], levels[4], levels[5]
    new = low if new < snap_low else (high if new > snap_high else new)
    return max(new, floor[ri, cj]) if has_floor else new


@njit(cache=True, inline="always")
def _stage_constants(h, weight, low, high, still):
    """The ``float32`` levels of :func:`_tile_combine`: ``(weight, h, low, high, snap_low,
    snap_high, tail_low, tail_high, still)`` (one flat tuple: numba's array analysis fails
    on nested ones through inlined calls)."""
    snap_low, snap_high = snap_levels(low, high)
    tail_low, tail_high = (1.0 - TAIL_FRACTION) * low, (1.0 - TAIL_FRACTION) * high
    return (
        F(weight), F(h), F(low), F(high), F(snap_low), F(snap_high), F(tail_low), F(tail_high),
        F(still),
    )  # fmt: skip


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _tile_combine(
    k, tile, U0, UK, R, OUT, ntx, ny, nx, levels, floor, has_floor, final, T, t, dt,
    tile_activity, tile_crossed, tile_fixed,
):  # fmt: skip
    """:func:`_combine_pass` on the ``k``-th listed tile (``levels``: :func:`_stage_constants`)."""
    low, tail_low, tail_high, still = levels[2], levels[6], levels[7], levels[8]
    r0, c0, r1, c1 = _tile_box(tile, ntx, ny, nx)
    if not final:  # the value alone: the bookkeeping is the final stage's
        for r in range(r0, r1):
            i, ri = np.uint64(r + GHOST), np.uint64(r)  # unsigned, as in _tile_rates
            for c in range(c0, c1):
                j, cj = np.uint64(c + GHOST), np.uint64(c)
                old = U0[i, j]
                new = _stage_value(old, UK[i, j], R[i, j], floor, has_floor, ri, cj, levels)
                OUT[i, j] = _snapped(new, floor, has_floor, ri, cj, levels)
        return
    west_end, east_start = c0 + GHOST, c0 + TILE_COLS - GHOST
    seen = np.int32(0)  # _FELL_* bits, or-ed over the tile
    top = np.int32(0)
    bottom = np.int32(0)
    crossed = 0
    for r in range(r0, r1):
        row = np.int32(0)
        i, ri = np.uint64(r + GHOST), np.uint64(r)
        for c in range(c0, c1):
            j, cj = np.uint64(c + GHOST), np.uint64(c)
            old = U0[i, j]
            new = _stage_value(old, UK[i, j], R[i, j], floor, has_floor, ri, cj, levels)
            drop = old - new
            hit = (old > F(0.0)) & (new <= F(0.0))  # branch-free, so the loop vectorizes
            when = t + dt * np.float64(old) / max(np.float64(drop), 1e-300)
            T[ri, cj] = when if hit else T[ri, cj]
            crossed += hit
            new = _snapped(new, floor, has_floor, ri, cj, levels)
            # Motion is a real fall, not a snap: the snap down is not the scheme's, and
            # a wisp snapped back up has not moved. A fall within the lower tail is no
            # motion, one within the upper tail only reaches neighbours (TAIL_FRACTION).
            moved = (drop > still) & (new != old) & (old > tail_low)
            at_rest = (new == low) | (has_floor & (new == floor[ri, cj]))
            row |= (
                (_FELL if moved else np.int32(0))
                | (_FELL_CORE if moved & (new < tail_high) else np.int32(0))
                | (_FELL_WEST if moved & (c < west_end) else np.int32(0))
                | (_FELL_EAST if moved & (c >= east_start) else np.int32(0))
                | (np.int32(0) if at_rest else _ASTIR)
            )
            OUT[i, j] = new
        seen |= row
        top |= row if r < r0 + GHOST else np.int32(0)
        bottom |= row if r >= r0 + TILE_ROWS - GHOST else np.int32(0)
    tile_activity[k] = (
        (MOVED if seen & _FELL_CORE else 0)
        | (NEAR_TOP if top & _FELL else 0)
        | (NEAR_BOTTOM if bottom & _FELL else 0)
        | (NEAR_WEST if seen & _FELL_WEST else 0)
        | (NEAR_EAST if seen & _FELL_EAST else 0)
    )
    tile_crossed[k] = crossed
    tile_fixed[k] = (seen & _ASTIR) == 0


@njit(cache=False, parallel=True, fastmath=True, error_model="numpy")
def _combine_pass(
    U0, UK, R, OUT, tiles, n_tiles, ntx, ny, nx, h, dt, weight, low, high, floor, has_floor,
    final, T, t, still, tile_activity, tile_crossed, tile_fixed,
):  # fmt: skip
    """One Shu–Osher stage ``OUT = U0 + weight·(UK − U0 + h·R)``, clipped and constrained.

    The result is clipped to ``[low, high]`` and raised to ``floor`` (the clipped
    ``−obstacle_sdf``), the state constraint. Written as an increment of ``U0``, a cell with
    no rate keeps its value bit for bit. On the ``final`` stage ``OUT`` may be ``U0`` itself
    (a pointwise update): the first zero crossing of each cell in the step ``dt`` is
    interpolated linearly into ``T`` (finite: ``NOT_REACHED`` marks cells not reached yet),
    and each tile reports where its cells fell by more than ``still`` over the step (the
    activity bits of :data:`MOVED`), its crossings, and whether all its cells sit at ``low``
    or their floor. :data:`MOVED` leaves out the falls within either tail of the clip, the
    edge bits only those within the lower one (:data:`TAIL_FRACTION`). The earlier stages
    write the value alone: the bookkeeping took three times as long as the update (1.5
    against 0.5 ns per cell on the dense pass, 2026-12-22). An or-reduction of bits rather
    than float extrema keeps the final loop vectorizable.
    """
    levels = _stage_constants(h, weight, low, high, still)
    for k in prange(n_tiles):
        _tile_combine(
            k, tiles[k], U0, UK, R, OUT, ntx, ny, nx, levels, floor, has_floor, final, T, t,
            dt, tile_activity, tile_crossed, tile_fixed,
        )  # fmt: skip


@njit(cache=False, parallel=True, fastmath=True, error_model="numpy")
def _fused_pass(
    P, U0, R, Q, OUT, U, V, tiles, n_tiles, ntx, ny, nx, hx, hy, speed, weno, h, dt, weight,
    low, high, floor, has_floor, final, T, t, still, tile_activity, tile_crossed, tile_fixed,
):  # fmt: skip
    """A stage after the first: each tile's rates from ``P``, then its combination, in one pass.

    The step's ``dt`` is known once the first stage's CFL sums are, and a combination reads
    only its own cells' rates, so a tile can combine as soon as its rates are done: one
    parallel pass and barrier per stage instead of two, and no reduction of the CFL sums.
    ``OUT`` must not be ``P``, which the other tiles' stencils read.
    """
    inv_hx, inv_hy = F(1.0 / hx), F(1.0 / hy)
    levels = _stage_constants(h, weight, low, high, still)
    for k in prange(n_tiles):
        tile = tiles[k]
        _tile_rates(P, R, Q, U, V, tile, ntx, ny, nx, F(speed), weno, inv_hx, inv_hy)
        _tile_combine(
            k, tile, U0, P, R, OUT, ntx, ny, nx, levels, floor, has_floor, final, T, t, dt,
            tile_activity, tile_crossed, tile_fixed,
        )  # fmt: skip


@njit(cache=True)
def tile_states(P, ny, nx, low, high, state):
    """Flatness state of every tile of the padded field ``P`` into ``state`` (tile-major)."""
    ntx = -(-nx // TILE_COLS)
    for tile in range(state.size):
        block = _padded_block(P, tile, ntx, ny, nx)
        lo, hi = block.min(), block.max()
        state[tile] = LOW if hi == low else (HIGH if lo == high else MIXED)


@njit(cache=True)
def _ring_max(grid, out):
    """``out[a, b] = max of grid over the 3 × 3 tiles around (a, b)``; both ``(nty, ntx)``."""
    nty, ntx = grid.shape
    rows = np.empty_like(grid)
    for a in range(nty):
        g, r = grid[a], rows[a]
        r[0] = max(g[0], g[1]) if ntx > 1 else g[0]
        for b in range(1, ntx - 1):
            r[b] = max(max(g[b - 1], g[b]), g[b + 1])
        if ntx > 1:
            r[ntx - 1] = max(g[ntx - 2], g[ntx - 1])
    for a in range(nty):
        lo, hi = max(a - 1, 0), min(a + 2, nty)
        o = out[a]
        o[:] = rows[lo]
        for aa in range(lo + 1, hi):
            r = rows[aa]
            for b in range(ntx):
                o[b] = max(o[b], r[b])


@njit(cache=True)
def initial_activity(state, nty, ntx, active):
    """Mark in ``active`` the tiles that may move at the first step, from their flatness.

    A tile may move when it is mixed or its 3 × 3 neighbourhood holds both flat states:
    every non-constant stencil then holds a cell within one tile of such a tile.
    """
    grid = state.reshape(nty, ntx)
    near_low = np.empty((nty, ntx), dtype=np.int8)
    near_high = np.empty((nty, ntx), dtype=np.int8)
    _ring_max((grid == LOW).astype(np.int8), near_low)
    _ring_max((grid == HIGH).astype(np.int8), near_high)
    seed = (grid == MIXED) | ((near_low > 0) & (near_high > 0))
    active[:] = seed.ravel().astype(np.int8) * EVERYWHERE


@njit(cache=True)
def band_tiles(active, fixed, nty, ntx, tiles):
    """List into ``tiles`` every tile a stencil of which holds a cell that moved; return how many.

    A stencil is the cell's row and column, three cells each way, so a tile is listed when
    it moved itself or a cell of a tile beside it moved within three cells of their common
    edge (the activity bits of :data:`MOVED`), that tile having moved outside the clip's
    tails (:data:`TAIL_FRACTION`). Diagonal neighbours are never needed, and a neighbour
    across an edge that the motion kept away from is left out.
    """
    act = active.reshape(nty, ntx)
    n = 0
    for a in range(nty):
        for b in range(ntx):
            tile = a * ntx + b
            if fixed[tile]:
                continue
            listed = (
                (act[a, b] & MOVED) != 0
                or (a > 0 and (act[a - 1, b] & (MOVED | NEAR_BOTTOM)) == MOVED | NEAR_BOTTOM)
                or (a < nty - 1 and (act[a + 1, b] & (MOVED | NEAR_TOP)) == MOVED | NEAR_TOP)
                or (b > 0 and (act[a, b - 1] & (MOVED | NEAR_EAST)) == MOVED | NEAR_EAST)
                or (b < ntx - 1 and (act[a, b + 1] & (MOVED | NEAR_WEST)) == MOVED | NEAR_WEST)
            )
            if listed:
                tiles[n] = tile
                n += 1
    return n


@njit(cache=True)
def _release_tiles(A, B, C, tiles, n, next_tiles, n_next, listed, ntx, ny, nx):
    """Bring the stage buffers of the tiles that leave the band back to ``A``.

    Only those: a tile that stays is rewritten whole by the next step's stages before any
    stencil reads it. Copying every band tile after every step (the rule before this one)
    took 2.7 ns per cell, on one thread, of a step's ~20 ns on two (2026-12-22).
    """
    for k in range(n_next):
        listed[next_tiles[k]] = True
    for k in range(n):
        if not listed[tiles[k]]:
            _copy_tile(A, B, tiles[k], ntx, ny, nx)
            _copy_tile(A, C, tiles[k], ntx, ny, nx)
    for k in range(n_next):
        listed[next_tiles[k]] = False


@njit(cache=True)
def _copy_tile(src, dst, tile, ntx, ny, nx):
    _padded_block(dst, tile, ntx, ny, nx)[:] = _padded_block(src, tile, ntx, ny, nx)


@njit(cache=True)
def advance(
    fields,
    U,
    V,
    floor,
    has_floor,
    T,
    active,
    fixed,
    params,
    weno,
    t,
    t_end,
    max_steps,
    stall_steps,
    calm,
):
    """Advance the level set from time ``t`` by up to ``max_steps`` CFL-limited steps.

    ``fields = (A, B, C, R, Q)``, padded: ``A`` holds φ; ``B`` and ``C`` are stage buffers
    equal to ``A`` between steps outside the next step's band (:func:`_release_tiles`;
    ``A`` itself for forward Euler), their ghost cells all at ``high``; ``R`` and ``Q`` are
    scratch (rates, CFL sums). ``active`` holds each tile's activity bits (:data:`MOVED`:
    where a cell fell by more than ``stall_rate·dt`` at the last step) and ``fixed`` marks
    the tiles that can no longer change (both tile-major, updated here); ``params = (hx, hy,
    speed, low, high, cfl, stall_rate)``, ``cfl`` the Courant number of one forward Euler
    stage. WENO5 uses the four-stage, third-order strong-stability-preserving Runge–Kutta
    scheme SSPRK(4,3) (Spiteri & Ruuth 2002), whose stages are forward Euler steps of
    ``dt/2``: at the same Courant number per stage it takes four rate passes per ``2·Δ``
    where the three-stage TVD scheme of Shu & Osher (1988) takes six. First order is one
    forward Euler stage. Every stage of a step computes the band of :func:`band_tiles`; the
    first one's CFL sums set ``dt``, and the later ones combine each tile as soon as its
    rates are done (:func:`_fused_pass`).

    Returns ``(t, crossed, calm, done, work)``: the time reached, cells newly crossed, the
    count of consecutive steps in which no value fell faster than ``stall_rate`` (m/s; the
    band stays put while they are counted), whether the run is over (horizon reached,
    nothing left to move, or the front stalled for ``stall_steps`` steps), and the
    tile-stages computed.
    """
    A, B, C, R, Q = fields
    hx, hy, speed, low, high, cfl, stall_rate = params
    ny, nx = T.shape
    ntx = -(-nx // TILE_COLS)
    nty = -(-ny // TILE_ROWS)
    n_all = nty * ntx
    Qbits = Q.view(np.int32)
    tiles = np.empty(n_all, dtype=np.int64)
    next_tiles = np.empty(n_all, dtype=np.int64)
    listed = np.zeros(n_all, dtype=np.bool_)
    tile_alpha = np.empty(n_all, dtype=np.float32)
    alpha_bits = tile_alpha.view(np.int32)
    tile_activity = np.zeros(n_all, dtype=np.int64)
    tile_crossed = np.zeros(n_all, dtype=np.int64)
    tile_fixed = np.zeros(n_all, dtype=np.bool_)
    crossed_total = 0
    work = 0
    # Shu–Osher weights of each stage; every stage is a forward Euler step of dt / 2 (SSP
    # RK(4,3)) or dt (forward Euler), see the module docstring.
    weights = np.array([1.0, 1.0, 1.0 / 3.0, 1.0]) if weno else np.array([1.0])
    stage_dt = 0.5 if weno else 1.0
    n_stages = weights.size
    n = band_tiles(active, fixed, nty, ntx, tiles)
    for _ in range(max_steps):
        if t >= t_end or n == 0:
            return t, crossed_total, calm, True, work
        work += n * n_stages
        _rate_pass(A, R, Q, Qbits, U, V, tiles, n, ntx, ny, nx, hx, hy, speed, weno, alpha_bits)
        amax = np.float64(tile_alpha[:n].max())
        if amax == 0.0:
            return t, crossed_total, calm, True, work
        dt = min(cfl / amax / stage_dt, t_end - t)
        src = A
        for stage in range(n_stages):
            final = stage == n_stages - 1
            dst = A if final else (B if stage % 2 == 0 else C)
            if stage == 0:
                _combine_pass(
                    A, src, R, dst, tiles, n, ntx, ny, nx, dt * stage_dt, dt, weights[stage], low,
                    high, floor, has_floor, final, T, t, stall_rate * dt, tile_activity,
                    tile_crossed, tile_fixed,
                )  # fmt: skip
            else:
                _fused_pass(
                    src, A, R, Q, dst, U, V, tiles, n, ntx, ny, nx, hx, hy, speed, weno,
                    dt * stage_dt, dt, weights[stage], low, high, floor, has_floor, final, T, t,
                    stall_rate * dt, tile_activity, tile_crossed, tile_fixed,
                )  # fmt: skip
            src = dst
        t += dt
        crossed_total += tile_crossed[:n].sum()
        if not (tile_activity[:n] & MOVED).any():
            calm += 1  # the band stays where it was while the stall is confirmed
            if calm >= stall_steps:
                return t, crossed_total, calm, True, work
        else:
            calm = 0
            active[:] = 0
            for k in range(n):
                active[tiles[k]] = tile_activity[k]
        for k in range(n):
            if tile_fixed[k]:
                fixed[tiles[k]] = True
        n_next = band_tiles(active, fixed, nty, ntx, next_tiles)
        if n_stages > 1:
            _release_tiles(A, B, C, tiles, n, next_tiles, n_next, listed, ntx, ny, nx)
        tiles, next_tiles, n = next_tiles, tiles, n_next
    return t, crossed_total, calm, t >= t_end, work
