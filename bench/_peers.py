"""Peer solvers run on the same disk cases as ours: hj_reachability and scikit-fmm.

Both are optional (the ``bench`` extra); :func:`missing` names what is not installed so
``bench/reach.py`` can skip them with a note. Each adapter returns the MTTR in seconds on the
case grid, ``0`` inside the target and ``inf`` where the target is not reached, like
:func:`app.core.reach.min_time_to_reach`.
"""

from __future__ import annotations

import importlib.util
import itertools

import numpy as np

from app.core.reach.analytic import DiskCase

__all__ = ["HJ_SCHEMES", "hj_horizon", "hj_mttr", "missing", "skfmm_mttr"]

HJ_SCHEMES = ("weno5", "first")


def missing(method: str) -> str | None:
    """Why a peer ``method`` ("hj-…" or "skfmm") cannot run here, or ``None`` if it can."""
    modules = ("hj_reachability", "jax") if method.startswith("hj-") else ("skfmm",)
    absent = [m for m in modules if importlib.util.find_spec(m) is None]
    if absent:
        return f"{', '.join(absent)} not installed (pip install -e '.[bench]')"
    return None


def hj_horizon(case: DiskCase) -> float:
    """Final time (s) of the hj_reachability solve: 10 % beyond the largest exact MTTR.

    hj_reachability integrates to a given final time; the analytic solution tells how far that
    must be, so the peer does no work beyond what the comparison needs.
    """
    return 1.1 * float(np.max(case.exact[np.isfinite(case.exact)]))


def hj_mttr(case: DiskCase, scheme: str, horizon: float) -> np.ndarray:
    """MTTR (s) from hj_reachability's backward reachable tube, shape (n, n).

    The tube ``V(x, −t)`` starts at the target signed distance and is negative where the target
    can be reached within ``t``; the MTTR of a cell is the first zero crossing of ``V`` over a
    time array about one cell-crossing apart, interpolated linearly between frames. Frames are
    advanced with ``hj.step`` and crossings folded in as they come, so memory holds two frames
    (``hj.solve`` would keep them all). The grid's state is ``(y, x)`` so its arrays are indexed
    ``[row, col]`` like ours. WENO5 uses TVD-RK3 (the library's ``"very_high"`` accuracy),
    ``"first"`` first-order upwinding with forward Euler (``"low"``); both global Lax–Friedrichs
    with CFL 0.75, the library defaults, in JAX's default float32.
    """
    import hj_reachability as hj
    import jax.numpy as jnp

    class Drift(hj.ControlAndDisturbanceAffineDynamics):
        """``ẋ = w + a``, ``|a| ≤ s``, state ``(y, x)``; the control minimizes (reach)."""

        def __init__(self, w: tuple[float, float], speed: float) -> None:
            super().__init__(
                "min",
                "max",
                hj.sets.Ball(jnp.zeros(2), speed),
                hj.sets.Box(jnp.zeros(2), jnp.zeros(2)),
            )
            self.w = jnp.array(w)

        def open_loop_dynamics(self, state, time):
            return self.w

        def control_jacobian(self, state, time):
            return jnp.eye(2)

        def disturbance_jacobian(self, state, time):
            return jnp.zeros((2, 2))

    accuracy = {"weno5": "very_high", "first": "low"}[scheme]
    settings = hj.SolverSettings.with_accuracy(
        accuracy, hamiltonian_postprocessor=hj.solver.backwards_reachable_tube
    )
    n = case.n
    size = case.dx * (n - 1)
    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(np.array([0.0, 0.0]), np.array([size, size])), (n, n)
    )
    wx, wy = case.current
    dynamics = Drift((wy, wx), case.speed)

    # Frames a whole number of the solver's own time steps apart (its CFL bound for these
    # dynamics: CFL / Σ_i (|w_i| + s) / Δ_i), about one cell-crossing time, so frame boundaries
    # cost no extra sub-steps; the 1e-4 keeps float32 round-off from adding a tiny one.
    cfl_step = settings.CFL_number * case.dx / (abs(wx) + abs(wy) + 2 * case.speed)
    crossing = case.dx / (case.speed + float(np.hypot(wx, wy)))
    frame = max(1, int(crossing / cfl_step)) * cfl_step * (1 - 1e-4)
    times = -frame * np.arange(int(np.ceil(horizon / frame)) + 1)
    previous = np.asarray(case.target_sdf, dtype=np.float64)
    T = np.where(previous <= 0.0, 0.0, np.inf)
    values = jnp.asarray(case.target_sdf, dtype=jnp.float32)
    for t0, t1 in itertools.pairwise(times):
        values = hj.step(settings, dynamics, grid, t0, values, t1, progress_bar=False)
        current = np.asarray(values, dtype=np.float64)
        crossed = np.isinf(T) & (current <= 0.0)
        fraction = previous[crossed] / (previous[crossed] - current[crossed])
        T[crossed] = -t0 + (t0 - t1) * fraction
        previous = current
    return T


def skfmm_mttr(case: DiskCase) -> np.ndarray:
    """MTTR (s) by scikit-fmm's second-order fast marching: isotropic (still water) only."""
    import skfmm

    if case.current != (0.0, 0.0):
        raise ValueError("scikit-fmm solves the isotropic eikonal equation: still water only")
    T = np.asarray(
        skfmm.travel_time(
            case.target_sdf, np.full(case.target_sdf.shape, case.speed), case.dx, order=2
        )
    )
    return np.where(case.target_sdf <= 0.0, 0.0, T)
