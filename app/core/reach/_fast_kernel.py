"""Compiled kernels of the fast MTTR solver; :mod:`app.core.reach.fast` explains the method.

Everything here works on flat C-order arrays of the grid, node ``n = row * nx + col``. The
eight neighbours are numbered counter-clockwise from east, ``k = 0..7``; triangle ``k`` of a
node has its other two vertices at neighbours ``k`` and ``k + 1 (mod 8)``.

One marching loop solves two quantities (``mode``):

- ``TIME``: the minimum time to reach (s), from the exact Zermelo time of straight segments;
- ``CRITICAL``: the least speed through the water (m/s) that still reaches the target, a
  minimax over the path of the speed each piece needs. Unlike the time it is continuous
  across the edge of the reachable set, so it places that edge inside a cell.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["CRITICAL", "TIME", "classify", "init_front", "march", "reseed", "sweep"]

TIME = 0
CRITICAL = 1

FREE = 0
TARGET = 1
OBSTACLE = 2

_DC = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)  # column step of neighbour k
_DR = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)  # row step of neighbour k

_INF = math.inf
_IMPROVE = 1.0 - 1e-6  # a new value must beat the old by this factor (ends label correcting)
_ROOT_STEPS = 12  # at most, regula falsi steps of the minimax update
_ROOT_TOL = 1e-7  # relative tolerance on the crossing of the minimax update


# --------------------------------------------------------------------------- grid set-up


@njit(cache=True, nogil=True)
def classify(target_sdf, obstacle_sdf, kind, tri_mask, edge_mask, ny, nx):
    """Node kinds and, per node, which triangles and lone axis edges may be used.

    A triangle is usable when its three vertices are in the grid and outside the obstacle: a
    straight segment from the node to its far edge then stays in those three cells, so no
    path enters an obstacle cell or cuts between two diagonal obstacle cells. An axis edge
    with no usable triangle on either side (a one-cell corridor) is usable alone.
    """
    for n in range(ny * nx):
        if obstacle_sdf[n] <= 0.0:
            kind[n] = OBSTACLE
        elif target_sdf[n] <= 0.0:
            kind[n] = TARGET
        else:
            kind[n] = FREE
    for r in range(ny):
        for c in range(nx):
            n = r * nx + c
            tri_mask[n] = 0
            edge_mask[n] = 0
            if kind[n] == OBSTACLE:
                continue
            free = 0
            for k in range(8):
                rr = r + _DR[k]
                cc = c + _DC[k]
                if 0 <= rr < ny and 0 <= cc < nx and kind[rr * nx + cc] != OBSTACLE:
                    free |= 1 << k
            for k in range(8):
                k1 = (k + 1) & 7
                if (free >> k) & 1 and (free >> k1) & 1:
                    tri_mask[n] |= 1 << k
            for k in range(0, 8, 2):
                sides = (tri_mask[n] >> k) & 1 or (tri_mask[n] >> ((k + 7) & 7)) & 1
                if (free >> k) & 1 and not sides:
                    edge_mask[n] |= 1 << k


# --------------------------------------------------------------------------- segment costs


@njit(cache=True, nogil=True, inline="always")
def _zermelo(px, py, wx, wy, s):
    """Time ``T`` to cover displacement ``(px, py)`` with ``|ẋ − w| ≤ s``, and ``√disc``.

    ``T`` is the smallest positive root of ``T²(|w|² − s²) − 2T(w·Δ) + |Δ|² = 0``, written
    as ``|Δ|² / (w·Δ + √disc)`` so it stays exact when ``|w| ≈ s``; ``inf`` if infeasible.
    """
    d2 = px * px + py * py
    b = wx * px + wy * py
    disc = b * b + (s * s - wx * wx - wy * wy) * d2
    if disc < 0.0:
        return _INF, 0.0
    sq = math.sqrt(disc)
    den = b + sq
    if den <= 0.0:
        return _INF, 0.0
    return d2 / den, sq


@njit(cache=True, nogil=True, inline="always")
def _needed_speed(px, py, wx, wy):
    """Least speed through the water that moves along ``(px, py)`` in current ``w`` (m/s)."""
    along = wx * px + wy * py
    if along <= 0.0:
        return math.sqrt(wx * wx + wy * wy)
    return abs(wx * py - wy * px) / math.sqrt(px * px + py * py)


@njit(cache=True, nogil=True, inline="always")
def _time_point(px, py, vp, wx, wy, s):
    """Value of going straight to a point of value ``vp``, and the gradient of ``V`` it implies."""
    t, sq = _zermelo(px, py, wx, wy, s)
    if t == _INF:
        return _INF, 0.0, 0.0
    g1, g2 = _gradient(px, py, t, sq, wx, wy)
    return t + vp, g1, g2


@njit(cache=True, nogil=True, inline="always")
def _gradient(px, py, t, sq, wx, wy):
    """``∇V`` at the start of an optimal segment: ``−∇τ(Δ) = −(Δ − Tw)/√disc``."""
    if sq <= 0.0:
        return 0.0, 0.0
    return -(px - t * wx) / sq, -(py - t * wy) / sq


@njit(cache=True, nogil=True, inline="always")
def _time_segment(p1x, p1y, v1, p2x, p2y, v2, wx, wy, s):
    """``min over λ ∈ [0, 1]`` of ``τ(P1 + λ(P2 − P1)) + (1 − λ)V1 + λV2`` and its gradient.

    ``τ`` is convex in the displacement (the gauge of the velocity disk) and the interpolant
    is linear, so the sum is convex in λ. The interior minimum follows in closed form from
    ``∇τ(Δ) = â/(s + w·â)`` (``â`` the unit control): stationarity ``∇τ·e = −dV`` is
    ``â·(e + dV·w) = −s·dV``. Each proposed λ is evaluated exactly, so a proposal that is
    not the minimum only costs accuracy, never correctness.
    """
    ex = p2x - p1x
    ey = p2y - p1y
    dv = v2 - v1
    t1, sq1 = _zermelo(p1x, p1y, wx, wy, s)
    t2, sq2 = _zermelo(p2x, p2y, wx, wy, s)
    best = _INF
    bt = bsq = bqx = bqy = 0.0
    if t1 + v1 <= t2 + v2:
        if t1 < _INF:
            best, bt, bsq, bqx, bqy = t1 + v1, t1, sq1, p1x, p1y
    elif t2 < _INF:
        best, bt, bsq, bqx, bqy = t2 + v2, t2, sq2, p2x, p2y
    interior = True
    if t1 < _INF and t2 < _INF and sq1 > 0.0 and sq2 > 0.0:
        # Convexity: a non-negative slope at λ = 0 (non-positive at 1) settles it.
        slope1 = ((p1x - t1 * wx) * ex + (p1y - t1 * wy) * ey) / sq1 + dv
        slope2 = ((p2x - t2 * wx) * ex + (p2y - t2 * wy) * ey) / sq2 + dv
        interior = slope1 < 0.0 < slope2
    if interior:
        nx_ = ex + dv * wx
        ny_ = ey + dv * wy
        nn = nx_ * nx_ + ny_ * ny_
        if nn > 0.0:
            alpha = -s * dv / nn
            rest = 1.0 / nn - alpha * alpha
            if rest >= 0.0:
                beta = math.sqrt(rest)
                for sign in (-1.0, 1.0):
                    ax = alpha * nx_ - sign * beta * ny_
                    ay = alpha * ny_ + sign * beta * nx_
                    vx = wx + s * ax  # optimal velocity over ground
                    vy = wy + s * ay
                    den = ex * vy - ey * vx
                    if den == 0.0:
                        continue
                    lam = (p1y * vx - p1x * vy) / den
                    if 0.0 < lam < 1.0:
                        qx = p1x + lam * ex
                        qy = p1y + lam * ey
                        t, sq = _zermelo(qx, qy, wx, wy, s)
                        val = t + v1 + lam * dv
                        if val < best:
                            best, bt, bsq, bqx, bqy = val, t, sq, qx, qy
    if best == _INF:
        return _INF, 0.0, 0.0
    g1, g2 = _gradient(bqx, bqy, bt, bsq, wx, wy)
    return best, g1, g2


@njit(cache=True, nogil=True)
def _critical_segment(p1x, p1y, c1, p2x, p2y, c2, wx, wy):
    """``min over λ`` of ``max(needed speed along P(λ), (1 − λ)c1 + λc2)`` (minimax).

    The needed speed is quasi-convex in λ (it depends on the angle of ``P(λ)`` to ``w``
    only, which is monotone along an edge), the interpolant linear: the minimum is at the
    least needed speed, at an end, or where the two cross (found by regula falsi). The
    value returned is evaluated at an actual λ, so it is always achievable.
    """
    ex = p2x - p1x
    ey = p2y - p1y
    lam0 = -1.0
    cr1 = wx * ey - wy * ex
    if cr1 != 0.0:
        lam = -(wx * p1y - wy * p1x) / cr1
        if 0.0 <= lam <= 1.0 and wx * (p1x + lam * ex) + wy * (p1y + lam * ey) > 0.0:
            lam0 = lam
    if lam0 < 0.0:
        lam0 = 0.0
        if _needed_speed(p2x, p2y, wx, wy) < _needed_speed(p1x, p1y, wx, wy):
            lam0 = 1.0
    s0 = _needed_speed(p1x + lam0 * ex, p1y + lam0 * ey, wx, wy)
    i0 = c1 + lam0 * (c2 - c1)
    if i0 <= s0:
        return s0
    if c1 == c2:
        return i0
    end = 1.0 if c2 < c1 else 0.0
    s_end = _needed_speed(p1x + end * ex, p1y + end * ey, wx, wy)
    i_end = c1 + end * (c2 - c1)
    if s_end <= i_end:
        return i_end
    # Illinois regula falsi on h = needed − interpolant, negative at lam0, positive at end.
    lo = lam0
    hi = end
    f_lo = s0 - i0
    f_hi = s_end - i_end
    side = 0
    for _ in range(_ROOT_STEPS):
        m = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f_m = _needed_speed(p1x + m * ex, p1y + m * ey, wx, wy) - (c1 + m * (c2 - c1))
        if f_m < 0.0:
            lo = m
            f_lo = f_m
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi = m
            f_hi = f_m
            if side == 1:
                f_lo *= 0.5
            side = 1
        if abs(f_m) <= _ROOT_TOL * i0:
            break
    at_lo = c1 + lo * (c2 - c1)  # needed speed is below the interpolant there
    return min(at_lo, max(_needed_speed(p1x + hi * ex, p1y + hi * ey, wx, wy), c1 + hi * (c2 - c1)))


# --------------------------------------------------------------------------- local updates


@njit(cache=True, nogil=True, inline="always")
def _crossing(fa, fb):
    """Fraction from ``a`` toward ``b`` where the linear interpolant of ``f`` is zero.

    Callers order the ends so that ``a`` is the safe side: a non-finite value puts it there.
    """
    if not (math.isfinite(fa) and math.isfinite(fb)) or fa == fb:
        return 0.0
    return min(max(fa / (fa - fb), 0.0), 1.0)


@njit(cache=True, nogil=True, inline="always")
def _triangle(
    mode,
    n,
    a,
    b,
    pax,
    pay,
    pbx,
    pby,
    val,
    kind,
    sdf,
    entry,
    u,
    v,
    s,
    crit,
    gx,
    gy,
    best,
    reach,
    loose,
):
    """Candidate value (and gradient) of node ``n`` from the far edge ``a``–``b`` of a triangle.

    The edge carries the linear interpolant of the vertex values, with two refinements:

    - a target vertex contributes the point where the interpolated target SDF crosses zero
      (value 0), not the vertex itself, so the target boundary sits inside the cell;
    - (``crit`` given) a vertex outside the reachable set contributes the point where the
      interpolated critical speed equals ``s``, valued by extrapolating the reachable vertex
      along its own gradient — an interpolant with one ``inf`` end would be ``inf`` all along.

    ``reach`` is a lower bound on the time to the far edge; a triangle that cannot beat
    ``best`` by that bound is skipped (returns ``inf``).
    """
    va = val[a]
    vb = val[b]
    ta = kind[a] == TARGET
    tb = kind[b] == TARGET
    if ta and tb:
        return _INF, 0.0, 0.0
    if ta:
        th = _crossing(sdf[a], sdf[b])
        pax += th * (pbx - pax)
        pay += th * (pby - pay)
        va = entry[n] if entry.size else 0.0
    elif tb:
        th = _crossing(sdf[b], sdf[a])
        pbx += th * (pax - pbx)
        pby += th * (pay - pby)
        vb = entry[n] if entry.size else 0.0
    wx = 0.5 * u[n] + 0.25 * (u[a] + u[b])
    wy = 0.5 * v[n] + 0.25 * (v[a] + v[b])
    if mode == CRITICAL:
        if min(va, vb) >= best * _IMPROVE:
            return _INF, 0.0, 0.0
        if va == _INF:
            return max(_needed_speed(pbx, pby, wx, wy), vb), 0.0, 0.0
        if vb == _INF:
            return max(_needed_speed(pax, pay, wx, wy), va), 0.0, 0.0
        return _critical_segment(pax, pay, va, pbx, pby, vb, wx, wy), 0.0, 0.0
    if crit.size:
        if va == _INF and vb < _INF:
            va, pax, pay = _bridge(a, b, pax, pay, pbx, pby, vb, kind, u, v, s, crit, gx, gy, loose)
        elif vb == _INF and va < _INF:
            vb, pbx, pby = _bridge(b, a, pbx, pby, pax, pay, va, kind, u, v, s, crit, gx, gy, loose)
    if min(va, vb) + reach >= best * _IMPROVE:
        return _INF, 0.0, 0.0
    if va == _INF:
        return _time_point(pbx, pby, vb, wx, wy, s)
    if vb == _INF:
        return _time_point(pax, pay, va, wx, wy, s)
    return _time_segment(pax, pay, va, pbx, pby, vb, wx, wy, s)


@njit(cache=True, nogil=True, inline="always")
def _bridge(a, b, pax, pay, pbx, pby, vb, kind, u, v, s, crit, gx, gy, loose):
    """A finite stand-in for the ``inf`` end ``a`` of an edge whose end ``b`` is valued.

    With ``max|w| ≥ s`` some directions are infeasible, and an edge end can be ``inf`` for
    long while the interpolant needs it (cycles of such ends would stay ``inf`` for ever):

    - if ``a`` can go straight along the edge to ``b``, that time plus ``V_b`` bounds
      ``V_a`` from above, and is used for it (achievable, so it cannot leak);
    - else if ``a`` is outside the reachable set (critical speed ``≥ s``), the edge is
      cut where the interpolated critical speed equals ``s`` and the value there is
      extrapolated from ``b`` along ``∇V_b``.

    Returns the value and position of the new end (``inf`` and ``a`` when neither applies).
    """
    if kind[a] != TARGET:
        t, _ = _zermelo(pbx - pax, pby - pay, 0.5 * (u[a] + u[b]), 0.5 * (v[a] + v[b]), s)
        if t < _INF:
            return t + vb, pax, pay
    if math.isfinite(gx[b]) and (loose or crit[a] >= s):
        th = _crossing(s - crit[b], s - crit[a]) if crit[a] >= s else 1.0
        qx = pbx + th * (pax - pbx)
        qy = pby + th * (pay - pby)
        return vb + max(0.0, gx[b] * (qx - pbx) + gy[b] * (qy - pby)), qx, qy
    return _INF, pax, pay


@njit(cache=True, nogil=True, inline="always")
def _edge(mode, n, a, pax, pay, val, u, v, s):
    """Candidate of node ``n`` from going straight to neighbour ``a`` (lone axis edges)."""
    if val[a] == _INF:
        return _INF, 0.0, 0.0
    wx = 0.5 * (u[n] + u[a])
    wy = 0.5 * (v[n] + v[a])
    if mode == CRITICAL:
        return max(_needed_speed(pax, pay, wx, wy), val[a]), 0.0, 0.0
    return _time_point(pax, pay, val[a], wx, wy, s)


# --------------------------------------------------------------------------- heap


@njit(cache=True, nogil=True, inline="always")
def _push(hk, hn, size, key, node):
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= key:
            break
        hk[i] = hk[p]
        hn[i] = hn[p]
        i = p
    hk[i] = key
    hn[i] = node
    return size + 1


@njit(cache=True, nogil=True, inline="always")
def _sift_down(hk, hn, size, i):
    key = hk[i]
    node = hn[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hk[c + 1] < hk[c]:
            c += 1
        if hk[c] >= key:
            break
        hk[i] = hk[c]
        hn[i] = hn[c]
        i = c
    hk[i] = key
    hn[i] = node


@njit(cache=True, nogil=True)
def _compact(hk, hn, size, order):
    """Drop stale entries (key above the node's value) and re-heapify; returns the new size.

    Values only decrease and a node is pushed only when it improves, so at most one entry per
    node is live and the heap never needs more than one slot per node after compaction.
    """
    m = 0
    for i in range(size):
        if hk[i] == order[hn[i]]:
            hk[m] = hk[i]
            hn[m] = hn[i]
            m += 1
    for i in range(m // 2 - 1, -1, -1):
        _sift_down(hk, hn, m, i)
    return m


@njit(cache=True, nogil=True, inline="always")
def _offer(hk, hn, size, order, node, key):
    if size == hk.size:
        size = _compact(hk, hn, size, order)
    return _push(hk, hn, size, key, node)


# --------------------------------------------------------------------------- marching


@njit(cache=True, nogil=True)
def init_front(
    mode,
    val,
    order,
    gx,
    gy,
    crit,
    inq,
    kind,
    tri_mask,
    edge_mask,
    sdf,
    entry,
    normal_x,
    normal_y,
    u,
    v,
    ny,
    nx,
    dx,
    dy,
    s,
    hk,
    hn,
):
    """Set the target to 0 and give every free node beside it its direct value; heap them.

    A node next to the target reaches it through the points where the SDF, interpolated
    along the node's edges, crosses zero: on a triangle with two target vertices, the
    segment between the crossings on its two sides; with one, the segment from the crossing
    on the node's side to the crossing on the far edge. For a convex target those points lie
    in the target, so these times are achievable (upper bounds).
    """
    size = 0
    for n in range(ny * nx):
        if kind[n] == TARGET:
            val[n] = 0.0
            gx[n] = gy[n] = 0.0
            if mode == TIME and crit.size:
                # ∇V = n̂/(s − w·n̂) on the target boundary, from s|∇V| − w·∇V = 1 with ∇V ∥ n̂.
                den = s - u[n] * normal_x[n] - v[n] * normal_y[n]
                if den > 1e-6 * s:
                    gx[n] = normal_x[n] / den
                    gy[n] = normal_y[n] / den
                else:  # the current leaves the target faster than the vehicle can enter
                    gx[n] = gy[n] = _INF
    for r in range(ny):
        for c in range(nx):
            n = r * nx + c
            if kind[n] != FREE:
                continue
            best = _INF
            bgx = 0.0
            bgy = 0.0
            e0 = entry[n] if entry.size else 0.0
            for k in range(8):
                k1 = (k + 1) & 7
                a = (r + _DR[k]) * nx + c + _DC[k]
                b = (r + _DR[k1]) * nx + c + _DC[k1]
                if (tri_mask[n] >> k) & 1:
                    ta = kind[a] == TARGET
                    tb = kind[b] == TARGET
                    if not (ta or tb):
                        continue
                    pax = _DC[k] * dx
                    pay = _DR[k] * dy
                    pbx = _DC[k1] * dx
                    pby = _DR[k1] * dy
                    if ta and tb:
                        tha = 1.0 - _crossing(sdf[a], sdf[n])
                        thb = 1.0 - _crossing(sdf[b], sdf[n])
                        q1x, q1y, q2x, q2y = tha * pax, tha * pay, thb * pbx, thb * pby
                    elif ta:
                        tha = 1.0 - _crossing(sdf[a], sdf[n])
                        thb = _crossing(sdf[a], sdf[b])
                        q1x, q1y = tha * pax, tha * pay
                        q2x, q2y = pax + thb * (pbx - pax), pay + thb * (pby - pay)
                    else:
                        tha = 1.0 - _crossing(sdf[b], sdf[n])
                        thb = _crossing(sdf[b], sdf[a])
                        q1x, q1y = tha * pbx, tha * pby
                        q2x, q2y = pbx + thb * (pax - pbx), pby + thb * (pay - pby)
                    wx = 0.5 * u[n] + 0.25 * (u[a] + u[b])
                    wy = 0.5 * v[n] + 0.25 * (v[a] + v[b])
                    if mode == CRITICAL:
                        cand = _critical_segment(q1x, q1y, e0, q2x, q2y, e0, wx, wy)
                        cgx = cgy = 0.0
                    else:
                        cand, cgx, cgy = _time_segment(q1x, q1y, 0.0, q2x, q2y, 0.0, wx, wy, s)
                        if crit.size and not (ta and tb):
                            # The far edge beyond the crossing, up to the reachable-set edge.
                            c2, c2x, c2y = _triangle(
                                mode,
                                n,
                                a,
                                b,
                                pax,
                                pay,
                                pbx,
                                pby,
                                val,
                                kind,
                                sdf,
                                entry,
                                u,
                                v,
                                s,
                                crit,
                                gx,
                                gy,
                                _INF,
                                0.0,
                                False,
                            )
                            if c2 < cand:
                                cand, cgx, cgy = c2, c2x, c2y
                    if cand < best:
                        best, bgx, bgy = cand, cgx, cgy
                if (edge_mask[n] >> k) & 1 and kind[a] == TARGET:
                    th = 1.0 - _crossing(sdf[a], sdf[n])
                    wx = 0.5 * (u[n] + u[a])
                    wy = 0.5 * (v[n] + v[a])
                    if mode == CRITICAL:
                        cand = max(_needed_speed(_DC[k] * dx, _DR[k] * dy, wx, wy), e0)
                        cgx = cgy = 0.0
                    else:
                        cand, cgx, cgy = _time_point(
                            th * _DC[k] * dx, th * _DR[k] * dy, 0.0, wx, wy, s
                        )
                    if cand < best:
                        best, bgx, bgy = cand, cgx, cgy
            if best < _INF:
                val[n] = best
                gx[n] = bgx
                gy[n] = bgy
                size = _offer(hk, hn, size, order, n, order[n])
                inq[n] = 1
    return size


@njit(cache=True, nogil=True)
def march(
    mode,
    val,
    order,
    gx,
    gy,
    crit,
    seen,
    inq,
    skip_seen,
    kind,
    tri_mask,
    edge_mask,
    sdf,
    entry,
    u,
    v,
    ny,
    nx,
    dx,
    dy,
    s,
    inv_fast,
    hk,
    hn,
    size,
    max_pops,
    stop,
    cap,
):
    """Label-correcting Dijkstra: pop the smallest key, update the triangles that use it.

    The heap is keyed by ``order`` (the value itself, or a fixed key such as the target SDF)
    and holds lazily deleted entries: one is live while its key equals ``order[node]``.
    A node that improves after being popped is pushed again, so the loop ends at the fixed
    point of the discrete scheme even where the update is not causal. With ``skip_seen``
    popped nodes are final instead, and a triangle is evaluated once, when its second vertex
    is popped (the fast-marching rule). Nodes whose value exceeds ``cap`` are not expanded;
    popping a value above ``stop`` ends the march; at most ``max_pops`` nodes are popped.

    Returns ``(size, pops, first)``: the heap size left (0 when done), nodes popped, and
    nodes popped for the first time (``seen``).
    """
    pops = 0
    first = 0
    while size > 0 and pops < max_pops:
        key = hk[0]
        i = hn[0]
        size -= 1
        if size > 0:
            hk[0] = hk[size]
            hn[0] = hn[size]
            _sift_down(hk, hn, size, 0)
        if key != order[i]:
            continue
        inq[i] = 0
        if val[i] > stop:
            return 0, pops, first
        pops += 1
        if not seen[i]:
            seen[i] = 1
            first += 1
        ir = i // nx
        ic = i - ir * nx
        for k in range(8):
            xr = ir - _DR[k]
            xc = ic - _DC[k]
            if xr < 0 or xr >= ny or xc < 0 or xc >= nx:
                continue
            x = xr * nx + xc
            if kind[x] != FREE or (skip_seen and seen[x]):
                continue
            m = tri_mask[x]
            best = val[x]
            bgx = gx[x]
            bgy = gy[x]
            improved = False
            pkx = _DC[k] * dx
            pky = _DR[k] * dy
            reach_x = dx * inv_fast
            reach_y = dy * inv_fast
            alone = (edge_mask[x] >> k) & 1 != 0  # the straight move to i is a candidate alone
            for j in (k + 7, k + 1):  # the other vertex of the two triangles holding i
                j &= 7
                tri = j if j == ((k + 7) & 7) else k
                if not (m >> tri) & 1:
                    continue
                o = (xr + _DR[j]) * nx + xc + _DC[j]
                if skip_seen and not seen[o] and kind[o] != TARGET:
                    alone = True  # the triangle is done once o is final
                    continue
                reach = reach_x if _DR[tri] == 0 or _DR[(tri + 1) & 7] == 0 else reach_y
                if tri == k:
                    a, b, pax, pay, pbx, pby = i, o, pkx, pky, _DC[j] * dx, _DR[j] * dy
                else:
                    a, b, pax, pay, pbx, pby = o, i, _DC[j] * dx, _DR[j] * dy, pkx, pky
                cand, cgx, cgy = _triangle(
                    mode, x, a, b, pax, pay, pbx, pby, val, kind, sdf, entry, u, v, s,
                    crit, gx, gy, best, reach, False,
                )  # fmt: skip
                if cand < best * _IMPROVE:
                    best, bgx, bgy = cand, cgx, cgy
                    improved = True
            if alone:
                cand, cgx, cgy = _edge(mode, x, i, pkx, pky, val, u, v, s)
                if cand < best * _IMPROVE:
                    best, bgx, bgy = cand, cgx, cgy
                    improved = True
            if improved:
                val[x] = best
                gx[x] = bgx
                gy[x] = bgy
                if best <= cap and (mode == TIME or not inq[x]):
                    size = _offer(hk, hn, size, order, x, order[x])
                    inq[x] = 1
    return size, pops, first


@njit(cache=True, nogil=True)
def reseed(val, gx, gy, crit, kind, tri_mask, sdf, u, v, ny, nx, dx, dy, s, hk, hn, size):
    """Give ``inf`` nodes that the critical speed calls reachable a value; heap them.

    Run once the march has stopped: such a node rests on an edge with one ``inf`` end,
    valued by extrapolating the finite end along its gradient over the whole edge (a last
    resort, so it cannot displace an interpolated value). Returns the heap size.
    """
    empty = np.empty(0)
    for r in range(ny):
        for c in range(nx):
            n = r * nx + c
            if kind[n] != FREE or val[n] < _INF or crit[n] > s:
                continue
            best = _INF
            bgx = bgy = 0.0
            for k in range(8):
                if not (tri_mask[n] >> k) & 1:
                    continue
                k1 = (k + 1) & 7
                a = (r + _DR[k]) * nx + c + _DC[k]
                b = (r + _DR[k1]) * nx + c + _DC[k1]
                if val[a] == _INF and val[b] == _INF:
                    continue
                cand, cgx, cgy = _triangle(
                    TIME, n, a, b, _DC[k] * dx, _DR[k] * dy, _DC[k1] * dx, _DR[k1] * dy, val,
                    kind, sdf, empty, u, v, s, crit, gx, gy, best, 0.0, True,
                )  # fmt: skip
                if cand < best:
                    best, bgx, bgy = cand, cgx, cgy
            if best < _INF:
                val[n] = best
                gx[n] = bgx
                gy[n] = bgy
                size = _offer(hk, hn, size, val, n, best)
    return size


@njit(cache=True, nogil=True)
def sweep(val, dirty, kind, tri_mask, edge_mask, sdf, entry, u, v, ny, nx, dx, dy, lo, hi):
    """Four Gauss–Seidel sweeps (one per diagonal ordering) of the critical-speed update.

    The minimax is not causal: a node may rest on a larger neighbour downstream, and along
    a strong current such chains decay one node per heap round. A sweep in the direction of
    the chain settles it in one pass. Values only decrease and each is that of an actual
    λ, so the result stays achievable. Only nodes in ``(lo, hi]`` are updated (below, they
    are classified already; above, they do not matter), and only while ``dirty`` (a
    neighbour changed since their last update). Returns the number of nodes improved.
    """
    empty = np.empty(0)
    changed = 0
    for rs, cs in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        for i in range(ny):
            r = i if rs > 0 else ny - 1 - i
            for j in range(nx):
                c = j if cs > 0 else nx - 1 - j
                n = r * nx + c
                if not dirty[n] or kind[n] != FREE or val[n] <= lo or val[n] > hi:
                    continue
                dirty[n] = 0
                best = val[n]
                for k in range(8):
                    k1 = (k + 1) & 7
                    a = (r + _DR[k]) * nx + c + _DC[k]
                    b = (r + _DR[k1]) * nx + c + _DC[k1]
                    if (tri_mask[n] >> k) & 1:
                        cand, _, _ = _triangle(
                            CRITICAL, n, a, b, _DC[k] * dx, _DR[k] * dy, _DC[k1] * dx,
                            _DR[k1] * dy, val, kind, sdf, entry, u, v, 0.0, empty, empty,
                            empty, best, 0.0, False,
                        )  # fmt: skip
                        if cand < best * _IMPROVE:
                            best = cand
                    if (edge_mask[n] >> k) & 1 and kind[a] != TARGET:
                        cand, _, _ = _edge(CRITICAL, n, a, _DC[k] * dx, _DR[k] * dy, val, u, v, 0.0)
                        if cand < best * _IMPROVE:
                            best = cand
                if best < val[n]:
                    val[n] = best
                    changed += 1
                    for k in range(8):
                        rr = r + _DR[k]
                        cc = c + _DC[k]
                        if 0 <= rr < ny and 0 <= cc < nx:
                            dirty[rr * nx + cc] = 1
    return changed
