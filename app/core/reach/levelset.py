"""The paper's MTTR method: a time-dependent Hamilton–Jacobi level set (section II.B).

Let ``φ(x, τ)`` be the smallest value of the initial data ``φ0`` (the target's signed distance)
met within time ``τ`` by a trajectory of ``ẋ = w(x) + a``, ``|a| ≤ s``, starting at ``x``:
its zero sublevel set is the set of points that reach the target within ``τ``. Dynamic
programming over a short step ``dτ`` gives ``φ(x, τ + dτ) = min(φ, min_a φ(x + (w + a)dτ, τ))``,
hence, in forward time ``τ``,

    φ_τ + max(0, H(x, ∇φ)) = 0,   H(x, p) = s|p| − w(x)·p,   φ(x, 0) = φ0(x).

Sign check against the paper: its eq. 9, ``0 = φ_t + min[0, Ḡ]``, runs in backward time
``t = −τ`` (Mitchell's toolbox convention), where it reads ``φ_t + min(0, −H) = 0``, i.e.
``Ḡ(x, p) = −H = w·p − s|p| = min_{|a|≤s} p·(w + a)``: the control minimizes ``p·f`` because it
wants to reach (the paper prints ``max_a min_b`` for its control/disturbance pair; with no
disturbance only the control's minimum is consistent with reaching, which the analytic disk
cases confirm). The ``max(0, ·)`` freezes ``φ`` once it stops decreasing, so a cell stays
reached even when a current faster than ``s`` sweeps the reachable set past it.

The MTTR of a cell is the first time its ``φ`` crosses zero, interpolated linearly in the step.

Numerics (Osher & Fedkiw, *Level Set Methods*, ch. 5): local Lax–Friedrichs flux with
dissipation bounded over the local box of one-sided derivatives, Jiang–Peng WENO5 derivatives
with the four-stage, third-order strong-stability-preserving Runge–Kutta scheme SSPRK(4,3)
(``scheme="weno5"``; Spiteri & Ruuth 2002: every stage a forward Euler step of half the
step, so at the same Courant number per stage it needs two thirds of the rate evaluations of
the three-stage TVD scheme, for mean errors within 25 % of it on the disk cases) or
first-order one-sided differences with forward Euler (``scheme="first"``, monotone and
cheaper), CFL-limited steps from the largest ``αx/dx + αy/dy`` found. The kernel computes
in ``float32`` (see :mod:`._levelset_kernel`). Obstacles are a state constraint
``φ ← max(φ, −obstacle_sdf)`` after every stage.

Grid edge: a path that leaves the grid has left the problem and never reaches the target, so
the ghost cells beyond the edge hold the never-reached level ``+β`` for all time (``φ`` of a
path that starts outside), and at a cell on the edge the slope toward them is unbounded. By
Godunov's rule the flux there minimizes ``H`` over the half-line of slopes across the edge,
the state-constrained Hamiltonian: only pushes that keep the path in the grid count, and a
cell whose current carries every push out (its outward part ``≥ s``) never moves. Inside,
first-order stencils do not reach the ghosts and WENO5 ones that cross the jump to ``+β``
get weights of order ``(IS_smooth / IS_jump)²``, so nothing enters from beyond. Measured at
121² (8.3 m cells, ``s = 1`` m/s): a 1.5 m/s current out through the east edge and a disk
cut by it — every one of the 1,726 cells that reach the disk only beyond the edge stays
unreached by both schemes (linear extrapolation, the earlier treatment, reached 1,904 cells
too many); disks centred on an edge or a corner, still water or 0.5 m/s along the edge,
mean errors 0.009–0.012 s and at most 0.024 s on the edge cells (with the ghosts' jump left
in the edge flux, ``|p̄|`` is all normal slope and a front cannot run along the edge: the
edge row came up to 1.4 cell crossings late in still water, 8 in the current along it).
Where the edge cuts a target, the cut's corners behave like convex obstacle corners:
arrivals through them were 0.6–3 s late on that disk, under one cell crossed at ``|w| + s``.

Thin targets: ``φ`` stops falling at the least ``φ0`` a path can meet, so behind the front
of a target only a fraction of a cell deep, or one the grid edge cuts thin, a kink follows
at that depth and the front lags (a disk of 5 m radius, 1.5 m/s current, 8.3 m cells:
WENO5 1.4 % late, first order 21 % late with 1,142 cells of its cone lost; the same disk of
50 m: 0.01 % and 3.5 %). Likewise where the exact ``φ`` settles a fraction of a cell above
zero, numerical dissipation can take it below zero over a long run.

Narrow band: a nondecreasing ``g`` commutes with the min over trajectories and times and with
the obstacle max, so clipping ``φ`` to ``[−β, β]`` leaves its zero sublevel set, hence the
MTTR, unchanged; where a cell's whole stencil is clipped flat ``∇φ = 0`` and nothing changes,
so only tiles near the front are computed: those a stencil of which holds a cell that moved
at the last step outside the tails into which the scheme rounds the clip's kinks
(:mod:`._levelset_kernel`), which also leaves out the stalled flanks of a strong current's
cone. No value of the exact ``φ`` lies below the least of ``φ0`` either, so where the target
is shallower than ``β`` the lower clip is its deepest value (see :func:`_lowest_level`).
That is exact for the PDE, not for the scheme: WENO5 stencils and the Lax–Friedrichs flux reach a few cells downwind, so the smeared kinks
at ``±β`` leak into the front with a weight that falls geometrically with ``β``. On the disk
cases at 401² (2.5 m cells) ``β`` = 6 cells moves the MTTR by 5e-3 s on average, 12 cells by
2e-4 s (the default; the unclipped WENO5 error is 2e-5 s), 18 cells by 1e-5 s, measured
before the tails were left out (at 101² the 18-cell change is now 0.11 of the 12-cell one,
against 0.06 before). Memory is a few ``(ny, nx)`` arrays; no time frames are kept.

Accuracy and cost (``bench/reach.py``: 1 km square, 50 m disk, ``s = 1`` m/s, currents 0 /
0.5 / 1.5 m/s; warm wall seconds, best of 5, on the 2-core machine, measured 2026-12-22 at
01:15 with nothing else running): WENO5 at 401² has mean errors of 2.9e-4 / 2.9e-4 /
2.3e-3 s in 0.20 / 0.27 / 0.10 s, at 201² 5.9e-4 / 7.9e-4 / 9.9e-3 s in 0.05 / 0.10 /
0.03 s: 88–314× (201²) and 137–446× (401², against its first call) less time than
hj_reachability WENO5 in the same run, at 0.06–0.7 of its error. The machine's speed
varies: five minutes earlier the same code, best of 3, took 0.20 / 0.31 / 0.10 s.
The work is 38 / 65 / 20 million cell-stages at 401² (the clip's tails left out of the band,
:data:`._levelset_kernel.TAIL_FRACTION`; 48 / 82 / 27 million with them). On 2026-12-21,
before the tails were left out, the later stages fused with their combination
(:func:`._levelset_kernel._fused_pass`) and the stage buffers copied back only where tiles
leave the band, the same cases took 0.27 / 0.46 / 0.12 s; with tiles of 4 × 8 cells and an
eight-neighbour band, 0.63 / 1.23 / 0.43 s on a quiet machine, the rate loop then running
scalar (:data:`._levelset_kernel.TILE_COLS`). Before the activity band, SSPRK(4,3) and
``float32`` they took 0.71 / 1.27 / 1.00 s at 401² (errors 2.2e-4 / 2.3e-4 / 1.7e-3 s).
First order errs by 1.3 / 1.7 / 1.7 s at 401² (0.2–0.3 s, measured with the earlier tiles).
Peak RSS growth of a warm call is 8 MiB at 401² (about 55 MiB more on the first call of a
process: numba loading the kernel). Compiling the kernel on a fresh checkout takes
about 20 s. Two threads ran a 401² solve 1.6× faster than one while the other core was
free and 14× slower while another process held it, hence the measured choice in
:class:`_Threads`. Behind convex obstacle corners arrivals are about one cell-crossing time
late (first order in the cell size).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from app.core.errors import InvalidInput
from app.core.reach import _levelset_kernel as kernel
from app.core.reach.problem import Progress, ReachProblem

__all__ = ["SCHEMES", "solve"]

SCHEMES = ("weno5", "first")

CFL = {"weno5": 0.75, "first": 0.9}
"""Courant numbers of one forward Euler stage. WENO5: hj_reachability's 0.75 (per stage of
SSPRK(4,3), whose step is twice that); the disk-case errors moved by under 10 % between 0.5
and 0.9 with the three-stage scheme. First order: forward Euler is monotone up to 1."""

STALL_FRACTION = 1e-4
"""The front counts as stopped when no value falls faster than this fraction of the speed
(0.1 mm/s at 1 m/s). Slower than that are the scheme's own creeps, e.g. ~3e-5 m/s where an
enclosed region drains against a thin wall, which would otherwise leak through it after
days of simulated time."""

STALL_STEPS = 3
"""…for this many consecutive steps."""

STEPS_PER_REPORT = 16
"""Steps between progress reports (and returns from the compiled loop)."""

PROBE_STEPS = 2
"""Steps of a batch that tries the other thread count (see :class:`_Threads`)."""


def solve(
    problem: ReachProblem,
    *,
    scheme: str = "weno5",
    band: float = 12.0,
    progress: Progress | None = None,
) -> np.ndarray:
    """Minimum time to reach ``problem``'s target by evolving the level set to the horizon.

    The run stops at ``problem.horizon``, when every free cell is reached, or when the front
    has stopped moving (no value falls faster than ``STALL_FRACTION · speed`` for
    ``STALL_STEPS`` steps), e.g. once a current faster than the speed has filled its cone.

    Parameters
    ----------
    problem : ReachProblem
        Validated input; its ``target_sdf`` (m) is the initial level set.
    scheme : {"weno5", "first"}
        Spatial and time discretization, see the module docstring.
    band : float
        Half-width ``β`` of the clipped band in cells of ``max(dx, dy)``, ≥ 3 (the WENO5
        stencil); ``inf`` updates every cell. Wider is slower and closer to the unclipped
        scheme (see the module docstring).
    progress : callable, optional
        Called with a nondecreasing fraction: ``max(t / horizon, reached / free cells)``
        (``reached / free cells`` alone without a horizon), and ``1.0`` at the end.

    Returns
    -------
    ndarray of float64, shape (ny, nx)
        Seconds to reach the target; ``0`` inside it; ``inf`` where it is not reached within
        the horizon, cannot be reached, or lies inside the obstacle.
    """
    if scheme not in SCHEMES:
        raise InvalidInput(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    try:
        band = float(band)
    except (TypeError, ValueError):
        raise InvalidInput(f"band must be a number of cells, got {band!r}") from None
    if not band >= 3.0:
        raise InvalidInput(f"band must be ≥ 3 cells (the WENO5 stencil) or inf, got {band}")
    beta = band * max(problem.dx, problem.dy) if math.isfinite(band) else _unclipped(problem)
    beta = float(kernel.F(beta))  # the clip levels are exact in the kernel's precision

    ny, nx = problem.shape
    g = kernel.GHOST
    phi0 = np.clip(problem.target_sdf, -beta, beta)
    obstacle = problem.obstacle
    has_floor = bool(np.isfinite(problem.obstacle_sdf).any())
    low = _lowest_level(phi0, beta)
    if has_floor:
        floor = np.clip(-problem.obstacle_sdf, -beta, beta)
        snap_low, snap_high = kernel.snap_levels(low, beta)
        floor[floor < snap_low] = low
        floor[floor > snap_high] = beta
        # Obstacle cells on its boundary (sdf = 0) must stay strictly unreached too.
        floor[obstacle] = np.maximum(floor[obstacle], 1e-9 * min(problem.dx, problem.dy))
        phi0 = np.maximum(phi0, floor)  # φ ← max(φ, −obstacle_sdf): the state constraint
    else:
        floor = np.zeros((1, 1))
    # The ghost cells hold the never-reached level +β for good (see the module docstring).
    A = np.full((ny + 2 * g, nx + 2 * g), beta, dtype=kernel.F)
    A[g:-g, g:-g] = phi0
    weno = scheme == "weno5"
    B, C = (A.copy(), A.copy()) if weno else (A, A)
    fields = (A, B, C, np.zeros_like(A), np.zeros_like(A))
    T = np.where(A[g:-g, g:-g] <= 0.0, 0.0, kernel.NOT_REACHED)
    u, v, floor = (a.astype(kernel.F) for a in (problem.u, problem.v, floor))
    nty, ntx = -(-ny // kernel.TILE_ROWS), -(-nx // kernel.TILE_COLS)
    state = np.empty(nty * ntx, dtype=np.int8)
    kernel.tile_states(A, ny, nx, low, beta, state)
    active = np.empty_like(state)
    kernel.initial_activity(state, nty, ntx, active)
    fixed = state == kernel.LOW
    params = (
        problem.dx,
        problem.dy,
        problem.speed,
        low,
        beta,
        CFL[scheme],
        STALL_FRACTION * problem.speed,
    )

    free = int(np.count_nonzero(~obstacle))
    reached = int(np.count_nonzero(T == 0.0))
    horizon = problem.horizon
    t, calm, done, reported = 0.0, 0, reached >= free, 0.0
    threads = _Threads()
    try:
        while not done:
            steps = threads.choose()
            start = time.perf_counter()
            t, crossed, calm, done, work = kernel.advance(
                fields,
                u,
                v,
                floor,
                has_floor,
                T,
                active,
                fixed,
                params,
                weno,
                t,
                horizon,
                steps,
                STALL_STEPS,
                calm,
            )
            threads.record(time.perf_counter() - start, work)
            reached += int(crossed)
            done = done or reached >= free
            if progress is not None and not done:
                fraction = reached / free
                if math.isfinite(horizon):
                    fraction = max(fraction, t / horizon)
                reported = max(reported, min(fraction, 1.0))
                progress(reported)
    finally:
        threads.restore()
    T[(T == kernel.NOT_REACHED) | obstacle] = np.inf
    if progress is not None:
        progress(1.0)
    return T


def _lowest_level(phi0: np.ndarray, beta: float) -> float:
    """The lower clip level: the least initial value, where that lies above ``−β``.

    ``φ`` is the least initial value met along a path (the obstacle's floor only raises it),
    so no value of the exact solution lies below the least of ``φ0``; below it lie only the scheme's undershoots, which in a
    rotating current sink a plateau there by creeps just above the stall rate for as long as
    one cares to run (measured: a solid-body vortex ran past 3,000 batches of steps), where
    tiles resting at the clip level are fixed and the run stops. A target without depth
    (least value above ``−2·SNAP·β``, where a value snapped down to the level would not
    have crossed zero first) keeps ``−β``.
    """
    deepest = float(kernel.F(phi0.min()))
    return deepest if -beta < deepest < -2.0 * kernel.SNAP * beta else -beta


def _unclipped(problem: ReachProblem) -> float:
    """The clip level of ``band=inf``: one that no value of ``φ`` reaches.

    ``φ`` only falls, or rises to the obstacle floor, so it stays within the largest finite
    ``|target_sdf|`` and ``|obstacle_sdf|``; the grid's diagonal on top keeps the clip clear
    of the scheme's overshoots. It is finite, unlike ``inf``, because the kernel assumes
    finite numbers and the ghost cells hold it: their jump enters the WENO5 smoothness
    indicators squared twice, which overflows for levels near the largest double.
    """
    extent = math.hypot(problem.shape[1] * problem.dx, problem.shape[0] * problem.dy)
    data = max(
        float(np.abs(a[np.isfinite(a)]).max(initial=0.0))
        for a in (problem.target_sdf, problem.obstacle_sdf)
    )
    return data + extent


class _Threads:
    """Picks numba's thread count for each batch of steps from measured throughput.

    Two threads shorten a step on an idle machine, but each stage ends in a barrier, so when
    another process holds a core they wait for it and run several times slower than one
    thread. Batches run on the cheaper count (seconds per tile-stage); the other count is
    retried on a short probe batch, at intervals that double while it keeps losing. The
    result does not depend on the count: every tile is computed the same way by any thread.
    """

    def __init__(self) -> None:
        self.saved = numba.get_num_threads()
        self.cost: dict[int, float] = {}
        self.best = self.saved
        self.current = self.saved
        self.batch = 0
        self.next_probe = 1
        self.interval = 1

    def choose(self) -> int:
        """Set the thread count for the next batch; return its number of steps."""
        self.batch += 1
        other = 1 if self.best != 1 else self.saved
        probing = other != self.best and self.batch == self.next_probe
        self.current = other if probing else self.best
        numba.set_num_threads(self.current)
        return PROBE_STEPS if probing else STEPS_PER_REPORT

    def record(self, seconds: float, work: int) -> None:
        """Note how long the batch just run took for ``work`` tile-stages."""
        if work:
            self.cost[self.current] = seconds / work
        if self.current != self.best:  # a probe
            if self.cost.get(self.current, math.inf) < self.cost.get(self.best, math.inf):
                self.best, self.interval = self.current, 1
            else:
                self.interval *= 2
            self.next_probe = self.batch + self.interval

    def restore(self) -> None:
        numba.set_num_threads(self.saved)
