"""Fast static MTTR solver: ordered semi-Lagrangian updates with label correction.

Solves ``s|∇V| − w·∇V = 1``, ``V = 0`` on the target, for ``ẋ = w(x) + a``, ``|a| ≤ s``
(paper eqs. 5, 9–10, as a static problem), on the grid nodes.

Method
------
Each node's value is the minimum, over the far edges of its eight neighbour triangles, of the
time of a straight segment to a point of the edge plus the linear interpolant of the value
there (a semi-Lagrangian update, so paths may take any direction, not only the stencil's).
The segment time is the exact Zermelo time: for a displacement ``Δ`` in the current ``w̄``
averaged over the triangle, the smallest positive root of ``T²(|w̄|² − s²) − 2T(w̄·Δ) + |Δ|²
= 0``, ``inf`` when ``Δ`` points outside the cone of reachable directions. The update is
convex along the edge and is minimised in closed form. Nodes are processed Dijkstra-like
from a heap; where the update is not causal (the current is comparable to the speed) a node
that improves after leaving the heap is pushed again, so the result is the fixed point of
the discrete scheme.

Near the target, the target SDF interpolated along grid edges places the boundary inside the
cell (nodes beside it reach the crossing points directly), so a signed distance target is
worth sub-cell accuracy.

Where the current is as strong as the vehicle somewhere (``max|w| ≥ s``) the reachable set
can end in the open, and the time jumps to ``inf`` across its edge; an interpolant with one
``inf`` end is ``inf`` everywhere, which would shrink the reachable set to the stencil's
own directions (for a current along x, to the strip straight upstream of the target). So a
first pass solves, with the same updates, the *critical speed* — the least speed through
the water from which the target can be reached, a minimax along the path of the speed each
segment needs. It is continuous across the edge of the reachable set (``{critical ≤ s}``);
its interpolant places that edge on each grid edge, and the time pass uses the reachable
part of such an edge, valued by extrapolating the reachable end along its own gradient.
The minimax is not causal (along a strong current a node rests on its downstream
neighbour, and such chains settle one node per heap round), so the heap pass is followed
by Gauss–Seidel sweeps in the four diagonal orders until nothing near ``s`` changes. When
the time march stops, nodes still ``inf`` that the critical speed calls reachable (their
far edges have one ``inf`` end that is itself reachable, as in a narrow cone of feasible
directions) are given a value by extrapolating the finite end over the whole edge, and the
march resumes from them; this repeats until no such node gains a value.

Cells whose obstacle SDF is ``≤ 0`` are never entered: a triangle is used only when its
three vertices are free, which keeps every segment inside the three cells and rules out
corner-cutting between diagonal obstacle cells.

Error direction
---------------
Every value is the time of an actual sequence of straight segments, up to the linear
interpolation of the value on the edges. Where the exact ``V`` is convex along grid edges
(a convex target in uniform current, and around single obstacle corners) that interpolant
is above ``V``, and a comparison argument on the fixed point gives ``V_fast ≥ V`` — an upper
bound, up to rounding (relative 1e-9 in tests). An improvement smaller than one part in
10⁶ is not taken (so label correction ends); that too only raises values. Exceptions:

- where ``V`` is concave along an edge — ridges where optimal paths from two sides meet,
  e.g. between two targets or behind an obstacle passable on both sides — interpolation
  falls below ``V``, by a small fraction of the time to cross a cell (two disks, still
  and weak current, 101²–401²: at most 0.04 ``h/s``);
- within about four cells of the edge of the reachable set when ``max|w| ≥ s``, where the
  extrapolation and the critical-speed edge can err either way (and cells within two cells
  of that edge may be misclassified reachable/unreachable);
- nodes valued by the end-of-march extrapolation (narrow cones of feasible directions, e.g.
  a push of 0.1 m/s across a 0.67 m/s current) and the nodes that rest on them: the linear
  extrapolation of a convex ``V`` is below it;
- a spatially varying current is averaged over each triangle (first order in the cell size).

Reachability, checked at 201² on the disk for ``|w| = 1.0 / 1.01 / 1.02 / 1.05 s`` and in
a shear ``u = k s·y/L`` (``k = 1.1, 1.4``) whose fast water must escape into slow water
before it drifts off the grid (analytic reachable set, 101²): no cell misclassified more
than two cells from the edge. Known weaknesses, where the current is comparable to the
vehicle's speed:

- values are first order and converge slowly where ``|w| ≈ s`` over a region: in the
  swirl-and-shear flow of ``tests/core/test_reach_methods.py`` (161², ``s = 0.4``, max
  ``|w|`` 0.54) they are 5–19 % above the level-set solver's on 2 % of the reachable
  cells (99th percentile +11 %; +6 % at 321² on the same cells), 0.6 % on average;
- on the demo mission's bank push (0.1 m/s in a 0.67 m/s channel) the heap budget
  (:data:`_BUDGET`) freezes nodes before they settle, and values run far above the truth:
  the safety certificate (:mod:`app.core.certificate`) finds 2,700–3,200 cells per policy
  where push trajectories beach the drifter sooner, by up to ~650 s. That is why the policies
  use the level-set solver and this one is for previews. About 400 cells in the zero-current
  row past the outflow end stay ``inf`` that the level-set solver reaches (a drifter slows
  into that row and can push along it to a bank; triangles average the current away);
- near ``|w| = s`` finite values can also undershoot by several percent (``|w| = 1.01 s``:
  −8 % at five cells from the cone's edge, measured before the sweeps were added).

Accuracy and cost (1 km square, 50 m disk, ``s = 1`` m/s; CPU seconds on the 2-core dev
machine, which others shared, warm numba cache): mean error 0.084 / 0.090 / 0.95 % of ``V``
at 401² for currents 0 / 0.5 / 1.5 m/s in 0.11 / 0.11 / 0.33 s (the sweeps of the critical
speed cost about 0.15 s of that), 0.035 / 0.037 / 0.42 % at 1001² in 0.8 / 0.7 / 1.3 s;
no cell misclassified more than two cells from the exact
reachable boundary; 60–90 bytes of arrays per node (10–15 MB at 401², half of it the heap
of ``2·ny·nx`` entries; measured peak RSS growth of a warm call 2–10 MB). The first call in
a process loads the compiled kernel from numba's cache (0.2–0.5 s); compiling it, on a
fresh checkout, takes about 15 s.
"""

from __future__ import annotations

import numpy as np

from app.core.reach import _fast_kernel as kernel
from app.core.reach.problem import Progress, ReachProblem

__all__ = ["solve"]

_CAUSAL_BELOW = 0.7
"""Up to this ``max|w| / s`` a node leaving the heap is taken as final. Measured at 401² on
the disk: the same errors as with label correction to four digits up to 0.7 (at 60 % of
the cost); from 0.75 on single-pass errors grow (0.17 % against 0.11 % at 0.8)."""

_BUDGET = 4
"""Heap pops per node after which nodes that left the heap are frozen. Label correction
converges in about 1.5 pops per node up to ``|w| = 0.95 s`` but needs more near ``|w| = s``;
freezing keeps the cost bounded but only raises values — the unsafe direction for
``V_shore`` (see the demo figures above)."""

_SWEEPS = 8
"""At most, rounds of four sweeps that settle the critical speed after its heap pass."""

_SWEEP_ABOVE = 0.9
"""Sweeps skip nodes whose critical speed is already below this fraction of ``s``."""

_REPORTS = 16
"""Progress calls per pass."""


def solve(problem: ReachProblem, *, progress: Progress | None = None) -> np.ndarray:
    """Minimum time to reach the target of ``problem`` (see the module docstring for the method).

    Parameters
    ----------
    problem : ReachProblem
        Checked input: target and obstacle SDFs, current, speed, spacing, horizon.
    progress : callable, optional
        Called with the fraction done, non-decreasing in ``[0, 1]``, about 16 times a pass
        and with ``1.0`` at the end.

    Returns
    -------
    ndarray of float64, shape (ny, nx)
        Seconds; ``0`` on the target, ``inf`` where the target cannot be reached (inside
        obstacles, beyond the reachable set, or later than ``problem.horizon``).
    """
    ny, nx = problem.shape
    size = ny * nx
    speed = problem.speed
    sdf = problem.target_sdf.ravel()
    u = problem.u.ravel()
    v = problem.v.ravel()
    kind = np.empty(size, np.int8)
    tri_mask = np.empty(size, np.uint8)
    edge_mask = np.empty(size, np.uint8)
    kernel.classify(sdf, problem.obstacle_sdf.ravel(), kind, tri_mask, edge_mask, ny, nx)
    free = kind == kernel.FREE
    wmax = float(np.sqrt((u * u + v * v).max()))
    marcher = _Marcher(problem, kind, tri_mask, edge_mask, wmax)
    crit = np.empty(0)
    first = 0.0
    if wmax >= speed:
        crit = marcher.critical(_share(progress, 0.0, 0.5), int(np.count_nonzero(free)))
        free &= crit <= speed
        first = 0.5
    T = marcher.time(crit, _share(progress, first, 1.0), int(np.count_nonzero(free)))
    T[T > problem.horizon] = np.inf
    if progress is not None:
        progress(1.0)
    return T.reshape(ny, nx)


def _share(progress: Progress | None, lo: float, hi: float) -> Progress | None:
    """``progress`` for one pass, mapping its fraction ``[0, 1]`` onto ``[lo, hi]``."""
    if progress is None:
        return None
    return lambda f: progress(lo + (hi - lo) * f)


class _Marcher:
    """The arrays one solve shares between its passes, and the two passes."""

    def __init__(self, problem, kind, tri_mask, edge_mask, wmax):
        self.p = problem
        self.kind, self.tri_mask, self.edge_mask = kind, tri_mask, edge_mask
        self.sdf = problem.target_sdf.ravel()
        self.u = problem.u.ravel()
        self.v = problem.v.ravel()
        self.wmax = wmax
        size = kind.size
        self.hk = np.empty(2 * size + 64)  # heap keys; compacted when full
        self.hn = np.empty(2 * size + 64, np.int64)  # heap nodes
        self.gx = np.zeros(size)  # ∇V of each node's update (time pass)
        self.gy = np.zeros(size)
        self.nrx = self.nry = np.empty(0)
        if wmax >= problem.speed:
            finite = np.clip(problem.target_sdf, -1e30, 1e30)  # an SDF may be ±inf far away
            gy, gx = np.gradient(finite, problem.dy, problem.dx)
            norm = np.hypot(gx, gy)
            norm[norm == 0.0] = 1.0
            self.nrx = (gx / norm).ravel()  # outward target normal
            self.nry = (gy / norm).ravel()

    def critical(self, report, expected):
        """Critical speed (m/s) per node, marched in order of distance to the target.

        The minimax is not causal in its own value (a node may rest on a larger neighbour),
        so the heap is keyed by the target SDF, which follows the paths to the target.
        Nodes above ``(s + max|w|)/2`` are not expanded: only values near ``s`` matter.
        Sweeps then settle the chains the heap pass leaves (see the module docstring).
        Entering the target where the current leaves it needs the outward current
        component ``max(0, w·n̂)``; that is the value at the target crossings.
        """
        entry = np.maximum(0.0, self.u * self.nrx + self.v * self.nry)
        cap = 0.5 * (self.p.speed + self.wmax)
        crit = self._march(
            kernel.CRITICAL, self.sdf, np.empty(0), entry, np.inf, cap, report, expected
        )
        p = self.p
        dirty = np.ones(crit.size, np.uint8)
        for _ in range(_SWEEPS):
            changed = kernel.sweep(
                crit, dirty, self.kind, self.tri_mask, self.edge_mask, self.sdf, entry,
                self.u, self.v, *p.shape, p.dx, p.dy, _SWEEP_ABOVE * p.speed, cap,
            )  # fmt: skip
            if not changed:
                break
        return crit

    def time(self, crit, report, expected):
        """Minimum time (s) per node, marched in order of time (label correcting)."""
        return self._march(
            kernel.TIME, None, crit, np.empty(0), self.p.horizon, np.inf, report, expected
        )

    def _march(self, mode, order, crit, entry, stop, cap, report, expected):
        p = self.p
        size = self.kind.size
        val = np.full(size, np.inf)
        if order is None:
            order = val  # the heap key is the value itself
        seen = np.zeros(size, np.uint8)
        inq = np.zeros(size, np.uint8)
        h = kernel.init_front(
            mode, val, order, self.gx, self.gy, crit, inq, self.kind, self.tri_mask,
            self.edge_mask, self.sdf, entry, self.nrx, self.nry, self.u, self.v,
            *p.shape, p.dx, p.dy, p.speed, self.hk, self.hn,
        )  # fmt: skip
        final = mode == kernel.TIME and self.wmax <= _CAUSAL_BELOW * p.speed
        inv_fast = 1.0 / (p.speed + self.wmax)
        chunk = max(expected // _REPORTS, 4096)
        pops = done = 0
        while h:
            final = final or pops > _BUDGET * expected
            h, n_pops, n_first = kernel.march(
                mode, val, order, self.gx, self.gy, crit, seen, inq, final, self.kind,
                self.tri_mask, self.edge_mask, self.sdf, entry, self.u, self.v, *p.shape,
                p.dx, p.dy, p.speed, inv_fast, self.hk, self.hn, h, chunk, stop, cap,
            )  # fmt: skip
            pops += n_pops
            done += n_first
            if report is not None:
                report(min(done / max(expected, 1), 1.0))
            if not h and mode == kernel.TIME and crit.size:
                h = kernel.reseed(
                    val, self.gx, self.gy, crit, self.kind, self.tri_mask, self.sdf, self.u,
                    self.v, *p.shape, p.dx, p.dy, p.speed, self.hk, self.hn, 0,
                )  # fmt: skip
        return val
