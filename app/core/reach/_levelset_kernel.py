"""Compiled narrow-band kernel of the level-set MTTR solver (see :mod:`.levelset`).

Level-set values live in arrays padded with ``GHOST`` cells on every side, indexed
``[row, col] = [y, x]`` like the rest of ``app.core``. The grid is cut into tiles of
``TILE_ROWS × TILE_COLS`` cells; a tile is *flat* when all its values equal the lower clip
level or all equal the upper one. A cell whose whole stencil is flat has ``∇φ = 0`` and no
update, so each Runge–Kutta stage computes rates only on the tiles near a non-flat one (the
band), recomputed every stage; what the band skips is exactly what a full-grid pass would
leave unchanged.

The column loops are branch-free so LLVM vectorizes them: ``error_model="numpy"`` drops the
zero-division branch, indices are unsigned (no wraparound select), float extrema, which
numba does not vectorize, are replaced by counts and integer maxima, and the crossing times
are a select rather than a conditional store. The two parallel passes are not cached
themselves: a cached parfor pulled into another cached function crashed on reload (numba
0.68); they are compiled into ``advance``, which is cached.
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
    "snap_levels",
    "tile_states",
]

GHOST = 3
"""Ghost cells per side: the WENO5 stencil reaches three cells along each axis."""

TILE_ROWS, TILE_COLS = 4, 8
"""Tile shape in cells: one ring of tiles covers the 3 cells a stencil reaches; rows of 8
cells keep the vectorized column loop busy."""

EPS_WENO = 1e-6
"""Jiang–Peng smoothness regularizer; derivatives of a signed distance are O(1)."""

SNAP = 1e-7
"""Values within this fraction of the clip range of a clip level are set to it: the scheme
leaves geometrically decaying wisps ahead of and behind the band (1e-5 m, 1e-9 m, … each few
cells on), which would otherwise keep tiles from ever being flat. Larger fractions cut the
band further but hold wisps at the upper level until they jump past it, which sets off a
slow numerical creep along the flanks of a strong current's cone (and delays the stall)."""

_1, _2, _3 = np.uint64(1), np.uint64(2), np.uint64(3)  # unsigned stencil offsets

NOT_REACHED = -1.0
"""Crossing time held by cells not reached yet (the kernel assumes finite numbers)."""

LOW, HIGH, MIXED = 0, 1, 2  # tile states: all −β, all +β, anything else


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _weno_correction(a, b, c, d):
    """Jiang–Peng Φ^WENO(a, b, c, d) of second differences (SIAM J. Sci. Comput. 2000).

    The weights ``αk = γk / (ε + ISk)²`` are normalized with a single division.
    """
    is0 = 13.0 * (a - b) * (a - b) + 3.0 * (a - 3.0 * b) * (a - 3.0 * b)
    is1 = 13.0 * (b - c) * (b - c) + 3.0 * (b + c) * (b + c)
    is2 = 13.0 * (c - d) * (c - d) + 3.0 * (3.0 * c - d) * (3.0 * c - d)
    e0 = EPS_WENO + is0
    e1 = EPS_WENO + is1
    e2 = EPS_WENO + is2
    q0, q1, q2 = e0 * e0, e1 * e1, e2 * e2
    inv = 1.0 / (q1 * q2 + 6.0 * q0 * q2 + 3.0 * q0 * q1)
    w0 = q1 * q2 * inv
    w2 = 3.0 * q0 * q1 * inv
    return w0 * (a - 2.0 * b + c) * (1.0 / 3.0) + (w2 - 0.5) * (b - 2.0 * c + d) * (1.0 / 6.0)


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _weno_pair(fm3, fm2, fm1, f0, fp1, fp2, fp3, inv_h):
    """Left- and right-biased fifth-order derivatives at the centre of seven samples."""
    central = (-(fm1 - fm2) + 7.0 * (f0 - fm1) + 7.0 * (fp1 - f0) - (fp2 - fp1)) * (
        inv_h * (1.0 / 12.0)
    )
    sm2 = (fm1 - 2.0 * fm2 + fm3) * inv_h
    sm1 = (f0 - 2.0 * fm1 + fm2) * inv_h
    s0 = (fp1 - 2.0 * f0 + fm1) * inv_h
    sp1 = (fp2 - 2.0 * fp1 + f0) * inv_h
    sp2 = (fp3 - 2.0 * fp2 + fp1) * inv_h
    return central - _weno_correction(sm2, sm1, s0, sp1), central + _weno_correction(
        sp2, sp1, s0, sm1
    )


@njit(cache=True, fastmath=True, error_model="numpy", inline="always")
def _llf_rate(pxm, pxp, pym, pyp, speed, wx, wy, inv_hx, inv_hy):
    """``(−max(0, Ĥ), αx/hx + αy/hy)`` from the one-sided derivatives of one cell.

    ``Ĥ`` is the local Lax–Friedrichs flux of ``H(p) = s|p| − w·p`` (Osher & Shu 1991):
    ``Ĥ = H(p̄) − αx (px⁺ − px⁻)/2 − αy (py⁺ − py⁻)/2`` with ``αx ≥ |∂H/∂px|`` over the
    local box of one-sided derivatives, bounded in closed form (a square root and a division
    per cell, against eight for the exact box maximum) and never above ``s + |wx|``.
    """
    px = 0.5 * (pxm + pxp)
    py = 0.5 * (pym + pyp)
    norm = math.sqrt(px * px + py * py)
    ham = speed * norm - wx * px - wy * py
    # ∂H/∂p = s·p/|p| − w. Over the box of one-sided derivatives, whose half-diagonal is at
    # most d = (|Δpx| + |Δpy|)/2 from p̄, the unit vector p/|p| moves by at most 2d/|p̄|.
    inv = 1.0 / norm if norm > 0.0 else 0.0
    spread = speed * min(abs(pxp - pxm) + abs(pyp - pym), 2.0 * norm) * inv
    spread = spread if norm > 0.0 else 2.0 * speed
    alpha_x = min(abs(speed * px * inv - wx) + spread, speed + abs(wx))
    alpha_y = min(abs(speed * py * inv - wy) + spread, speed + abs(wy))
    ham -= 0.5 * (alpha_x * (pxp - pxm) + alpha_y * (pyp - pym))
    # φ_τ = −max(0, Ĥ): the reached set never shrinks (paper eq. 9).
    return -max(ham, 0.0), alpha_x * inv_hx + alpha_y * inv_hy


@njit(cache=True)
def snap_levels(low, high):
    """Values below the first or above the second are set to ``low`` / ``high``."""
    return low + SNAP * (high - low), high - SNAP * (high - low)


@njit(cache=True)
def _fill_ghosts(P, ny, nx, low, high):
    """Extrapolate linearly into the ghost cells, within ``[low, high]``.

    Exact for a planar front crossing the edge; a current's characteristics that leave the
    grid see the edge slope continued, so the edge neither blocks nor feeds the front.
    """
    g = GHOST
    for i in range(g, g + ny):
        e0, step = P[i, g], P[i, g] - P[i, g + 1]
        for k in range(1, g + 1):
            P[i, g - k] = min(max(e0 + k * step, low), high)
        e0, step = P[i, g + nx - 1], P[i, g + nx - 1] - P[i, g + nx - 2]
        for k in range(1, g + 1):
            P[i, g + nx - 1 + k] = min(max(e0 + k * step, low), high)
    for j in range(g, g + nx):
        e0, step = P[g, j], P[g, j] - P[g + 1, j]
        for k in range(1, g + 1):
            P[g - k, j] = min(max(e0 + k * step, low), high)
        e0, step = P[g + ny - 1, j], P[g + ny - 1, j] - P[g + ny - 2, j]
        for k in range(1, g + 1):
            P[g + ny - 1 + k, j] = min(max(e0 + k * step, low), high)


@njit(cache=False, parallel=True, fastmath=True, error_model="numpy")
def _rate_pass(P, R, Q, Qbits, U, V, tiles, n_tiles, ntx, ny, nx, hx, hy, speed, weno, alpha_bits):
    """``R = −max(0, Ĥ)`` on the listed tiles; ``alpha_bits`` gets each tile's CFL sum.

    The column loop is branch-free so that it vectorizes; flat cells cost as much as others.
    The CFL sums go to the scratch ``Q`` and are reduced through ``Qbits``, its int64 view:
    the bit patterns of non-negative doubles sort like the numbers, and integer maxima
    vectorize (float ones do not, in numba). ``alpha_bits`` is likewise the int64 view of
    the per-tile maxima. Views are made by the caller: numba's parfors lose a view taken
    inside them.
    """
    inv_hx, inv_hy = 1.0 / hx, 1.0 / hy
    for k in prange(n_tiles):
        tile = tiles[k]
        r0 = (tile // ntx) * TILE_ROWS
        c0 = (tile % ntx) * TILE_COLS
        r1 = min(r0 + TILE_ROWS, ny)
        c1 = min(c0 + TILE_COLS, nx)
        bits = 0
        for r in range(r0, r1):
            # Unsigned indices: numba adds a wraparound select to every signed index, which
            # keeps LLVM from vectorizing the column loop. All offsets stay non-negative.
            i, ri = np.uint64(r + GHOST), np.uint64(r)
            for c in range(c0, c1):
                j, cj = np.uint64(c + GHOST), np.uint64(c)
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
                rate, asum = _llf_rate(
                    pxm, pxp, pym, pyp, speed, U[ri, cj], V[ri, cj], inv_hx, inv_hy
                )
                R[i, j] = rate
                Q[i, j] = asum
            for c in range(c0, c1):
                bits = max(bits, Qbits[i, np.uint64(c + GHOST)])
        alpha_bits[k] = bits


@njit(cache=False, parallel=True, fastmath=True, error_model="numpy")
def _combine_pass(
    U0,
    UK,
    R,
    OUT,
    tiles,
    n_tiles,
    ntx,
    ny,
    nx,
    dt,
    weight,
    low,
    high,
    floor,
    has_floor,
    has_rate,
    final,
    T,
    t,
    still,
    state,
    tile_moving,
    tile_crossed,
):
    """One Shu–Osher stage ``OUT = U0 + weight·(UK − U0 + dt·R)``, clipped and constrained.

    ``R`` counts as zero on tiles without ``has_rate`` (their stencils are flat this stage).
    The result is clipped to ``[low, high]`` and raised to ``floor`` (the clipped
    ``−obstacle_sdf``), the state constraint. Written as an increment of ``U0``, a cell with
    no rate keeps its value bit for bit. On the ``final`` stage ``OUT`` may be ``U0`` itself
    (a pointwise update): the first zero crossing of each cell is interpolated linearly into
    ``T`` (finite: ``NOT_REACHED`` marks cells not reached yet), and each tile reports how
    many of its cells fell by more than ``still`` and its crossings. Every stage updates the
    tiles' flatness. Counts rather than float extrema keep the loop vectorizable.
    """
    for k in prange(n_tiles):
        tile = tiles[k]
        r0 = (tile // ntx) * TILE_ROWS
        c0 = (tile % ntx) * TILE_COLS
        c1 = min(c0 + TILE_COLS, nx)
        moving = 0
        crossed = 0
        n_low = 0
        n_high = 0
        rate_scale = dt if has_rate[tile] else 0.0
        snap_low, snap_high = snap_levels(low, high)
        r1 = min(r0 + TILE_ROWS, ny)
        for r in range(r0, r1):
            i, ri = np.uint64(r + GHOST), np.uint64(r)  # unsigned, as in _rate_pass
            for c in range(c0, c1):
                j, cj = np.uint64(c + GHOST), np.uint64(c)
                old = U0[i, j]
                new = min(max(old + weight * (UK[i, j] - old + rate_scale * R[i, j]), low), high)
                if has_floor:
                    new = max(new, floor[ri, cj])
                drop = old - new
                if final:  # branch-free, so the loop stays vectorized
                    hit = (old > 0.0) & (new <= 0.0)
                    when = t + dt * old / max(drop, 1e-300)
                    T[ri, cj] = when if hit else T[ri, cj]
                    crossed += hit
                new = low if new < snap_low else (high if new > snap_high else new)
                if has_floor:
                    new = max(new, floor[ri, cj])  # the floor is snapped alike (snap_levels)
                # Motion is a real fall, not a snap: the snap down is not the scheme's, and
                # a wisp snapped back up has not moved.
                moving += (drop > still) & (new != old)
                n_low += new == low
                n_high += new == high
                OUT[i, j] = new
        size = (r1 - r0) * (c1 - c0)
        state[tile] = LOW if n_low == size else (HIGH if n_high == size else MIXED)
        if final:
            tile_moving[k] = moving
            tile_crossed[k] = crossed


@njit(cache=True)
def tile_states(P, ny, nx, low, high, state):
    """Flatness state of every tile of the padded field ``P`` into ``state`` (tile-major)."""
    ntx = -(-nx // TILE_COLS)
    for tile in range(state.size):
        r0 = (tile // ntx) * TILE_ROWS + GHOST
        c0 = (tile % ntx) * TILE_COLS + GHOST
        block = P[r0 : min(r0 + TILE_ROWS, ny + GHOST), c0 : min(c0 + TILE_COLS, nx + GHOST)]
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
def band_tiles(state, nty, ntx, tiles):
    """List into ``tiles`` the tiles whose stencils may be non-flat; return how many.

    A tile is a seed when it is mixed or its 3 × 3 neighbourhood holds both flat states:
    every non-constant stencil then holds a cell within one tile of a seed, and the band is
    every tile within one ring of a seed (one ring covers the three cells a stencil reaches).
    """
    grid = state.reshape(nty, ntx)
    near_low = np.empty((nty, ntx), dtype=np.int8)
    near_high = np.empty((nty, ntx), dtype=np.int8)
    _ring_max((grid == LOW).astype(np.int8), near_low)
    _ring_max((grid == HIGH).astype(np.int8), near_high)
    seed = ((grid == MIXED) | ((near_low > 0) & (near_high > 0))).astype(np.int8)
    band = np.empty((nty, ntx), dtype=np.int8)
    _ring_max(seed, band)
    n = 0
    flat = band.ravel()
    for tile in range(flat.size):
        if flat[tile]:
            tiles[n] = tile
            n += 1
    return n


@njit(cache=True)
def _copy_tile(src, dst, tile, ntx, ny, nx):
    r0 = (tile // ntx) * TILE_ROWS + GHOST
    c0 = (tile % ntx) * TILE_COLS + GHOST
    r1 = min(r0 + TILE_ROWS, ny + GHOST)
    c1 = min(c0 + TILE_COLS, nx + GHOST)
    dst[r0:r1, c0:c1] = src[r0:r1, c0:c1]


@njit(cache=True)
def advance(
    fields, U, V, floor, has_floor, T, state, params, weno, t, t_end, max_steps, stall_steps, calm
):
    """Advance the level set from time ``t`` by up to ``max_steps`` CFL-limited steps.

    ``fields = (A, B, C, R, Q)``, padded: ``A`` holds φ; ``B`` and ``C`` are stage buffers
    equal to ``A`` between steps (``A`` itself for forward Euler); ``R`` and ``Q`` are
    scratch (rates, CFL sums). ``state`` is the tiles' flatness and
    ``params = (hx, hy, speed, low, high, cfl, stall_rate)``. WENO5 uses the three stages of
    the TVD Runge–Kutta scheme of Shu & Osher (1988), first order one forward Euler stage.
    Each stage computes rates on the tiles whose stencils may be non-flat and updates every
    tile changed so far in the step (a Runge–Kutta stage also moves cells whose rate is zero
    now but was not at an earlier stage).

    Returns ``(t, crossed, calm, done, work)``: the time reached, cells newly crossed, the
    count of consecutive steps in which no value fell faster than ``stall_rate`` (m/s),
    whether the run is over (horizon reached, nothing left to move, or the front stalled for
    ``stall_steps`` steps), and the tile-stages computed.
    """
    A, B, C, R, Q = fields
    hx, hy, speed, low, high, cfl, stall_rate = params
    ny, nx = T.shape
    ntx = -(-nx // TILE_COLS)
    nty = -(-ny // TILE_ROWS)
    n_all = nty * ntx
    Qbits = Q.view(np.int64)
    rate_tiles = np.empty(n_all, dtype=np.int64)
    step_tiles = np.empty(n_all, dtype=np.int64)
    has_rate = np.zeros(n_all, dtype=np.bool_)
    in_step = np.zeros(n_all, dtype=np.bool_)
    tile_alpha = np.empty(n_all)
    alpha_bits = tile_alpha.view(np.int64)
    tile_moving = np.zeros(n_all, dtype=np.int64)
    tile_crossed = np.zeros(n_all, dtype=np.int64)
    crossed_total = 0
    work = 0
    weights = np.array([1.0, 0.25, 2.0 / 3.0]) if weno else np.array([1.0])
    n_stages = weights.size
    for _ in range(max_steps):
        if t >= t_end:
            return t, crossed_total, calm, True, work
        dt = 0.0
        n_step = 0
        src = A
        for stage in range(n_stages):
            final = stage == n_stages - 1
            n_rate = band_tiles(state, nty, ntx, rate_tiles)
            if stage == 0 and n_rate == 0:
                return t, crossed_total, calm, True, work
            work += n_rate
            for k in range(n_rate):
                tile = rate_tiles[k]
                has_rate[tile] = True
                if not in_step[tile]:
                    in_step[tile] = True
                    step_tiles[n_step] = tile
                    n_step += 1
            _fill_ghosts(src, ny, nx, low, high)
            _rate_pass(
                src,
                R,
                Q,
                Qbits,
                U,
                V,
                rate_tiles,
                n_rate,
                ntx,
                ny,
                nx,
                hx,
                hy,
                speed,
                weno,
                alpha_bits,
            )
            if stage == 0:
                amax = tile_alpha[:n_rate].max()
                if amax == 0.0:
                    return t, crossed_total, calm, True, work
                dt = min(cfl / amax, t_end - t)
            dst = A if final else (B if stage == 0 else C)
            _combine_pass(
                A,
                src,
                R,
                dst,
                step_tiles,
                n_step,
                ntx,
                ny,
                nx,
                dt,
                weights[stage],
                low,
                high,
                floor,
                has_floor,
                has_rate,
                final,
                T,
                t,
                stall_rate * dt,
                state,
                tile_moving,
                tile_crossed,
            )
            for k in range(n_rate):
                has_rate[rate_tiles[k]] = False
            src = dst
        for k in range(n_step):
            tile = step_tiles[k]
            in_step[tile] = False
            if n_stages > 1:
                _copy_tile(A, B, tile, ntx, ny, nx)
                _copy_tile(A, C, tile, ntx, ny, nx)
        t += dt
        crossed_total += tile_crossed[:n_step].sum()
        if tile_moving[:n_step].sum() == 0:
            calm += 1
            if calm >= stall_steps:
                return t, crossed_total, calm, True, work
        else:
            calm = 0
    return t, crossed_total, calm, t >= t_end, work
