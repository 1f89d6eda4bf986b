"""Policy assembly for one (tidal window, path choice), as in section III.B of the paper.

- ``V_shore``: minimum time for the current plus a worst-case push of speed ``ā_push`` to
  carry the drifter into ``T_shore`` (``b̄ = 0``). It measures danger, so it must never
  over-estimate: the solver's error bound is taken off (see :data:`SHORE_MARGIN`).
- ``V_center``: minimum time to reach ``T_center`` at speed ``ā − b̄`` (the differential game
  against ``|b| ≤ b̄`` reduces to that), never entering ``T_shore``.
- ``L*``: unit vector of ``−∇V_center`` (eq. 8). Where ``V_center`` is infinite the fallback
  is to steer away from the nearest bank (up the gradient of the distance to ``T_shore``).
- ``L = {V_center ≤ center_s} ∩ C`` and ``D = {V_shore ≤ shore_s} \\ L``.
- A feasibility report: cells of ``D`` from which ``L`` cannot be reached before ``V_shore``
  runs out, where the guarantee (2) of the paper fails with these parameters. A drifting
  drifter enters ``D`` across its edge and switches the motors on there, so the check is made
  on the entry cells (danger cells beside drifting water); cells deeper in ``D`` are reached
  only through a failing entry cell, or by a drifter launched there.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import ndimage

from app.core.geometry import PathChoice, PathTargets, contour_lines, mask_outline
from app.core.grid import Grid
from app.core.mission import Mission, TidalWindow
from app.core.policyfile import GridRef, PolicyData, PolicyMeta, encode
from app.core.reach import Progress, min_time_to_reach, optimal_heading

__all__ = ["HORIZON_FACTOR", "SHORE_MARGIN", "Feasibility", "Policy", "build_policy", "grid_ref"]

SHORE_MARGIN = (0.01, 1.0)
"""``(relative, cells)`` taken off ``V_shore``: the fast solver over-estimates by at most about
1 % plus the time to cross one cell at the push speed, so ``V_shore·(1 − 0.01) − dx/ā_push``
stays a lower bound (checked against exact solutions in ``tests/core/test_policy.py``)."""


_FOUR = ndimage.generate_binary_structure(2, 1)


HORIZON_FACTOR = 4.0
"""Both solves stop at ``HORIZON_FACTOR · shore_s`` seconds: beyond that no threshold or
decision looks. ``V_shore`` is stored as that horizon there (still a lower bound) and
``V_center`` as ``inf`` (still an upper bound)."""


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Where the paper's guarantee (2) fails for a policy.

    Attributes
    ----------
    failing : ndarray of bool, shape (ny, nx)
        Entry cells of ``D`` (beside drifting water) whose time to reach ``L``
        (``V_center − center_s``, ``inf`` if unreachable) is not shorter than ``V_shore``, the
        time the current needs to beach the drifter.
    danger_cells, entry_cells, failing_cells : int
        Danger cells in the safe set, those on its entry edge, and how many of those fail.
    worst_deficit_s : float
        Largest ``V_center − center_s − V_shore`` over failing cells, seconds (0 if none;
        ``inf`` if some danger cell cannot reach ``L`` at all).
    """

    failing: np.ndarray
    danger_cells: int
    entry_cells: int
    failing_cells: int
    worst_deficit_s: float

    @property
    def ok(self) -> bool:
        return self.failing_cells == 0

    def summary(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "danger_cells": self.danger_cells,
            "entry_cells": self.entry_cells,
            "failing_cells": self.failing_cells,
            "failing_fraction": self.failing_cells / max(self.entry_cells, 1),
            "worst_deficit_s": self.worst_deficit_s,
        }


@dataclass(frozen=True, eq=False)
class Policy:
    """An assembled policy: the file's content plus what the planner shows about it."""

    data: PolicyData
    grid: Grid
    targets: PathTargets
    target_region: np.ndarray
    danger_region: np.ndarray
    feasibility: Feasibility
    timings: dict[str, float] = field(default_factory=dict)

    def encode(self) -> bytes:
        """The policy file (format v1)."""
        return encode(self.data)

    def contours(self) -> dict[str, Any]:
        """GeoJSON (lon/lat) of the danger line ``V_shore = shore_s`` (red in the paper's
        Figs. 6–7), the target line ``V_center = center_s`` (green) and the failing cells."""
        meta = self.data.meta
        danger = contour_lines(
            self.data.V_shore, self.grid, meta.shore_s, properties={"role": "danger"}
        )
        target = contour_lines(
            self.data.V_center, self.grid, meta.center_s, properties={"role": "target"}
        )
        failing = mask_outline(
            self.feasibility.failing, self.grid, properties={"role": "infeasible"}
        )
        features = danger["features"] + target["features"] + failing["features"]
        return {"type": "FeatureCollection", "features": features}


def grid_ref(grid: Grid) -> GridRef:
    """The policy file's georeference of a mission grid."""
    return GridRef(grid.epsg, grid.x0, grid.y0, grid.dx, grid.dy, grid.nx, grid.ny)


def build_policy(
    mission: Mission,
    window: TidalWindow,
    choice: PathChoice,
    *,
    created: Any,
    method: str = "fast",
    progress: Progress | None = None,
) -> Policy:
    """Assemble the policy of ``choice`` in ``window``'s current.

    Parameters
    ----------
    mission : Mission
        Geometry, grid, speeds (m/s) and thresholds (s).
    window : TidalWindow
        The steady current ``(u, v)`` (m/s) and when it applies.
    choice : PathChoice
        Shore and center regions.
    created : datetime
        Timezone-aware creation time recorded in the file.
    method : {"fast", "levelset"}
        MTTR solver.
    progress : callable, optional
        Fraction done in ``[0, 1]``.
    """
    report = progress or (lambda fraction: None)
    grid = mission.grid
    meta = PolicyMeta(
        grid=grid_ref(grid),
        a_max=mission.a_max,
        b_max=mission.b_max,
        a_push=mission.a_push,
        validity=window.validity,
        window=window.name,
        path_choice=choice.name,
        mission=mission.name,
        created=created,
        center_s=mission.center_s,
        shore_s=mission.shore_s,
    )
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    targets = mission.targets(choice, window)
    timings["targets_s"] = time.perf_counter() - clock

    horizon = HORIZON_FACTOR * mission.shore_s
    clock = time.perf_counter()
    V_shore = min_time_to_reach(
        targets.shore_sdf, window.u, window.v, mission.a_push, grid.spacing,
        horizon=horizon, method=method, progress=lambda f: report(0.45 * f),
    )  # fmt: skip
    V_shore = np.minimum(_lower_bound(V_shore, grid, mission.a_push), horizon)
    timings["v_shore_s"] = time.perf_counter() - clock

    clock = time.perf_counter()
    V_center = min_time_to_reach(
        targets.center_sdf, window.u, window.v, mission.a_max - mission.b_max, grid.spacing,
        obstacle=targets.shore_sdf, horizon=horizon, method=method,
        progress=lambda f: report(0.45 + 0.45 * f),
    )  # fmt: skip
    timings["v_center_s"] = time.perf_counter() - clock

    clock = time.perf_counter()
    hx, hy = _heading_with_fallback(V_center, targets.shore_sdf, grid)
    safe = ~targets.shore_mask
    target_region = (V_center <= mission.center_s) & safe
    danger_region = (V_shore <= mission.shore_s) & ~target_region
    in_reach = safe & ~mission.beyond_reach()
    feasibility = _feasibility(
        V_shore, V_center, danger_region, target_region, in_reach, mission.center_s
    )
    data = PolicyData(meta, V_shore, V_center, hx, hy, safe)
    timings["assembly_s"] = time.perf_counter() - clock
    report(1.0)
    return Policy(data, grid, targets, target_region, danger_region, feasibility, timings)


def _lower_bound(V: np.ndarray, grid: Grid, speed: float) -> np.ndarray:
    relative, cells = SHORE_MARGIN
    margin = cells * max(grid.dx, grid.dy) / speed
    return np.where(V > 0, np.maximum(V * (1 - relative) - margin, 0.0), 0.0)


def _heading_with_fallback(
    V_center: np.ndarray, shore_sdf: np.ndarray, grid: Grid
) -> tuple[np.ndarray, np.ndarray]:
    """Optimal heading, or away from the nearest bank where ``V_center`` gives none."""
    hx, hy = optimal_heading(V_center, grid.spacing)
    gy, gx = np.gradient(shore_sdf, grid.dy, grid.dx)
    norm = np.hypot(gx, gy)
    fallback = np.isnan(hx) & (V_center > 0) & (norm > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        hx = np.where(fallback, gx / norm, hx)
        hy = np.where(fallback, gy / norm, hy)
    return hx, hy


def _feasibility(
    V_shore: np.ndarray,
    V_center: np.ndarray,
    danger: np.ndarray,
    target: np.ndarray,
    safe: np.ndarray,
    center_s: float,
) -> Feasibility:
    drifting = safe & ~danger & ~target
    beside_drifting = ndimage.binary_dilation(drifting, structure=_FOUR) & danger
    with np.errstate(invalid="ignore"):
        deficit = V_center - center_s - V_shore
    failing = beside_drifting & (deficit >= 0)  # inf - finite: L unreachable from there
    worst = float(deficit[failing].max()) if failing.any() else 0.0
    return Feasibility(
        failing, int((danger & safe).sum()), int(beside_drifting.sum()), int(failing.sum()), worst
    )
