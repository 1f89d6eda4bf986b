"""Minimum-time-to-reach (MTTR) solvers for ``ẋ = w(x) + a``, ``|a| ≤ speed``.

Grid convention, used everywhere in ``app.core``: arrays are indexed ``[row, col] = [y, x]``,
row 0 is the southern-most row, ``u`` is the east (x) and ``v`` the north (y) current in m/s,
lengths are metres and times seconds.
"""

from __future__ import annotations

import numpy as np

from app.core.errors import InvalidInput
from app.core.reach import fast, levelset
from app.core.reach.heading import optimal_heading
from app.core.reach.problem import Progress, ReachProblem, mask_to_signed_distance

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "Progress",
    "ReachProblem",
    "mask_to_signed_distance",
    "min_time_to_reach",
    "optimal_heading",
]

METHODS = ("fast", "levelset")

DEFAULT_METHOD = "levelset"
"""The solver of every policy unless asked otherwise: the level-set solver passes the analytic
checks and the safety certificate before any repair (``tests/core/test_certificate.py``);
``"fast"`` over-estimates ``V_shore`` by hundreds of seconds on the demo and is for previews."""


def min_time_to_reach(
    target: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    speed: float,
    spacing: float | tuple[float, float],
    *,
    obstacle: np.ndarray | None = None,
    horizon: float | None = None,
    method: str = DEFAULT_METHOD,
    scheme: str | None = None,
    progress: Progress | None = None,
) -> np.ndarray:
    """Minimum time (s) to reach ``target`` moving at ``speed`` through the current ``(u, v)``.

    Solves ``speed·|∇V| − w·∇V = 1`` with ``V = 0`` on the target (paper eqs. 5, 9–10).

    Parameters
    ----------
    target : ndarray, shape (ny, nx)
        Boolean mask, or signed distance in metres (negative inside) for sub-cell accuracy.
    u, v : ndarray of float, shape (ny, nx)
        East and north current, m/s.
    speed : float
        Controlled speed through the water, m/s, > 0.
    spacing : float or (float, float)
        ``dx`` or ``(dx, dy)`` in metres.
    obstacle : ndarray, shape (ny, nx), optional
        Mask or signed distance of cells no trajectory may enter.
    horizon : float, optional
        Times beyond this many seconds are reported as ``inf`` (and the levelset solver stops).
    method : {"levelset", "fast"}
        ``"levelset"`` (:data:`DEFAULT_METHOD`): the paper's time-dependent HJ PDE (first
        zero crossing). ``"fast"``: compiled static solver, first order, for previews; an
        upper bound (within ~1 % mean error) except near ridges and the edge of the reachable
        set, and it misclassifies cells where the current is comparable to the speed (see
        ``fast``).
    scheme : {"weno5", "first"}, optional
        Spatial scheme of ``method="levelset"`` (default ``"weno5"``).
    progress : callable, optional
        Called with the fraction done in ``[0, 1]``.

    Returns
    -------
    ndarray of float64, shape (ny, nx)
        Seconds; ``0`` inside the target, ``inf`` where the target cannot be reached (or not
        within ``horizon``) and inside obstacles.
    """
    problem = ReachProblem.build(target, u, v, speed, spacing, obstacle=obstacle, horizon=horizon)
    if method == "fast":
        if scheme is not None:
            raise InvalidInput("scheme applies to method='levelset' only")
        T = fast.solve(problem, progress=progress)
    elif method == "levelset":
        T = levelset.solve(problem, scheme=scheme or "weno5", progress=progress)
    else:
        raise InvalidInput(f"method must be one of {METHODS}, got {method!r}")
    T[T > problem.horizon] = np.inf
    T[problem.obstacle] = np.inf
    T[problem.target] = 0.0
    if progress is not None:
        progress(1.0)
    return T
