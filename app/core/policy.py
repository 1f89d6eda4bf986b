"""Policy assembly for one (tidal window, path choice), as in section III.B of the paper.

- ``V_shore``: minimum time for the current plus a worst-case push of speed ``ā_push + δ`` to
  carry the drifter into ``T_shore`` (``b̄ = 0``; ``δ`` the mission's model error, see
  ``docs/architecture.md``, *Model error*). It measures danger, so it must never
  over-estimate: the solver's measured error is taken off (see :data:`SHORE_MARGIN`), and the
  safety certificate (:mod:`app.core.certificate`) integrates push strategies in the current
  from every safe cell and lowers any value an achieved beaching time beats (repair). Policy
  files carry only the certified values.
- ``V_center``: minimum time to reach ``T_center`` at speed ``ā − b̄ − δ`` (the differential
  game against ``|b| ≤ b̄ + δ`` reduces to that), never entering ``T_shore``.
- ``L*``: unit vector of ``−∇V_center`` (eq. 8). Where ``V_center`` is infinite the fallback
  is to steer away from the nearest bank (up the gradient of the distance to ``T_shore``).
- ``L = {V_center ≤ center_s} ∩ C`` and ``D = {V_shore ≤ shore_s} \\ L``.
- A feasibility report: cells of ``D`` from which ``L`` cannot be reached before ``V_shore``
  runs out, where the guarantee (2) of the paper fails with these parameters. A drifter with
  its motors off enters ``D`` across its edge — from drifting water, or straight out of ``L``
  — and switches the motors on there, so the check is made on those entry cells; cells deeper
  in ``D`` are reached only through a failing entry cell, or by a drifter launched there.
  Failures are located by place (lon/lat and the nearest region), and safe water that cannot
  reach ``T_center`` at all (cut off by another path's lane) is counted and mapped.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from scipy import ndimage

from app.core.certificate import STRATEGIES, Certificate, achieved_beaching_times, is_violation
from app.core.errors import InvalidInput
from app.core.geometry import PathChoice, PathTargets, contour_lines, mask_outline
from app.core.grid import Grid
from app.core.mission import Mission, TidalWindow
from app.core.policyfile import GridRef, PolicyData, PolicyMeta, encode
from app.core.reach import (
    DEFAULT_METHOD,
    Progress,
    mask_to_signed_distance,
    min_time_to_reach,
    optimal_heading,
)

__all__ = [
    "HORIZON_FACTOR",
    "MAX_PLACES",
    "SHORE_MARGIN",
    "SHORE_PAD",
    "Feasibility",
    "Policy",
    "build_policy",
    "grid_ref",
    "shore_lower_bound",
    "shore_times",
]

SHORE_MARGIN = (0.01, 4.0)
"""``(relative, cells)`` taken off ``V_shore`` after each cell takes the least value of itself
and its four neighbours (:func:`shore_lower_bound`): ``min₄V·(1 − relative) − cells·h/(|w(x)|
+ ā_push)``, ``h`` the larger cell size: the solver's measured error, not an assumption.

The level-set solver misplaces its front by up to about a cell. Where ``V_shore`` is smooth
that costs the time to cross a few cells *where the cell is*, at the local speed ``|w(x)| +
ā_push`` (a bound of the front's speed there): the time term. Where it is steep, one cell of
position is many seconds, and only a shift of position covers it: at land tips thinner than a
cell, on ridges between two banks, and on fronts where a current leaving the bank nearly
balances the push. That is the neighbours' minimum; a neighbour on land counts 0, so water
beside a land cell is 0 (no stencil resolves a tip finer than a cell).

Measured against the certificate's achieved beaching times on three samples of 400 random
rivers (``tests/core/test_certificate.py``'s generator, 5 m cells, grids padded by
:data:`SHORE_PAD`): the time term alone (1 % plus four cells, the earlier rule, which left no
violation on any shipped policy) left 68, 154 and 302 violating cells in 23, 42 and 52
rivers, worst 95, 120 and 153 s. With the neighbours' minimum, three cells left 0 on all
three samples but one cell (3 s over) on a river hypothesis shrank to (the narrowest channel
and fork); four cells leave 0 there, on the samples, and in three of four further runs of 300
draws (the fourth found a river, shrunk to the smallest island in a fast rotation, with one
cell 3 s over). The 3 × 3 minimum with three cells failed the 40 draws of
``test_the_default_solve_passes_before_repair_on_random_rivers`` and one further run (5 s
over); the minimum over water neighbours only left 9–24 cells on the samples. Against the
earlier rule it moves ``D``'s edge out by about a cell where ``V_shore`` is steep across a bank
(``h/ā_push`` seconds): on the demo ``L`` is 4–16 % smaller, and the oxbow's stress run
beached drifters at its former ``shore_s`` of 200 s, hence its 170 s
(:mod:`app.core.scenarios.bend`). The certificate repairs whatever a strategy still beats."""

SHORE_PAD = 4
"""Cells by which ``V_shore``'s grid is extended beyond every edge (:func:`shore_times`).

The solver takes a path that leaves the grid as having left the problem. Where the current
crosses an open edge beside a bank, a drifter can hug the edge and beach on a path the grid's
last rows do not resolve, and the solver over-estimates there. On the padded grid those paths
lie inside, and paths that leave and come back, or beach just beyond the edge, count too:
more paths to the same target can only lower the exact values, so a bound for the padded
problem is one for every path in the grid. The signed distance is extended linearly (a bank
crossing the edge runs on straight, a bank just beyond it stays there), the current as it is
at the edge. Measured on three samples of 400 random rivers (``tests/core/test_certificate.py``'s
generator, 5 m cells, :data:`SHORE_MARGIN`), violations before repair: unpadded 306 cells in
70 rivers (worst 482 s), 353 in 77 (499 s) and 592 in 99 (512 s), of them 228, 183 and 282
within 4 cells of the edge; padded by four cells 68 in 23 (95 s), 154 in 42 (120 s) and 302
in 52 (153 s), of them 0, 1 and 4 within 4 cells of the edge (two and three cells of padding
gave the same on the first two samples, one cell left 5 there on the second). The rest lie
inside (``docs/status.md``, Known limits). Four cells: the WENO5 stencil's three and one."""

_FOUR = ndimage.generate_binary_structure(2, 1)
_EIGHT = ndimage.generate_binary_structure(2, 2)

HORIZON_FACTOR = 2.0
"""Both solves stop at ``HORIZON_FACTOR · shore_s`` seconds. No threshold or decision looks
further: ``D`` needs ``V_shore`` up to ``shore_s``, feasibility ``V_center`` up to
``shore_s + center_s``. ``V_shore`` is stored as that horizon less the margin beyond it (still
a lower bound) and ``V_center`` as ``inf`` (still an upper bound; the heading falls back to
steering away from the bank there)."""

MAX_PLACES = 20
"""Failing places (connected groups of failing entry cells) listed in the report, largest
first; the counts cover all of them."""


@dataclass(frozen=True, eq=False)
class Feasibility:
    """Where the paper's guarantee (2) fails for a policy.

    Attributes
    ----------
    failing : ndarray of bool, shape (ny, nx)
        Entry cells of ``D`` whose time to reach ``L`` (``V_center − center_s``, ``inf`` if
        unreachable) is not shorter than ``V_shore``, the time the current needs to beach the
        drifter.
    cut_off : ndarray of bool, shape (ny, nx)
        Safe water with no path through safe water to ``T_center`` (strips cut off by another
        path's lane): a drifter there can never be steered to the centre.
    danger_cells, entry_cells, failing_cells : int
        Danger cells in the safe set, those a drifter with its motors off enters first (beside
        drifting water or beside ``L``), and how many of those fail.
    unreachable_cells : int
        Failing entry cells from which ``L`` cannot be reached at all (within the horizon).
    worst_deficit_s : float
        Largest finite ``V_center − center_s − V_shore`` over failing cells, seconds (0 if
        none); the unreachable ones are counted in ``unreachable_cells`` instead.
    center_unreachable_cells : int
        Safe water in the reach where ``V_center`` is infinite (cut off, against the current,
        or beyond the horizon).
    places : list of dict
        Up to :data:`MAX_PLACES` connected groups of failing cells, largest first: ``cells``,
        ``unreachable_cells``, ``worst_deficit_s`` (finite or None), ``lon``, ``lat`` of the
        group's worst cell and ``region``, the label of the mission region nearest to it.
    """

    failing: np.ndarray
    cut_off: np.ndarray
    danger_cells: int
    entry_cells: int
    failing_cells: int
    unreachable_cells: int
    worst_deficit_s: float
    center_unreachable_cells: int
    places: list[dict[str, Any]] = field(default_factory=list)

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
            "unreachable_cells": self.unreachable_cells,
            "worst_deficit_s": self.worst_deficit_s,
            "cut_off_cells": int(self.cut_off.sum()),
            "center_unreachable_cells": self.center_unreachable_cells,
            "places": self.places,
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
    certificate: Certificate
    timings: dict[str, float] = field(default_factory=dict)

    def encode(self) -> bytes:
        """The policy file (format v1)."""
        return encode(self.data)

    def report(self) -> dict[str, Any]:
        """The feasibility summary with the safety certificate under ``certificate``: what
        the planner, the API and ``driftnav policy inspect`` show about the policy."""
        return {**self.feasibility.summary(), "certificate": self.certificate.summary()}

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
        if self.feasibility.cut_off.any():
            cut_off = mask_outline(
                self.feasibility.cut_off, self.grid, properties={"role": "cut_off"}
            )
            features += cut_off["features"]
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
    method: str = DEFAULT_METHOD,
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
    method : {"levelset", "fast"}
        MTTR solver (see :data:`DEFAULT_METHOD`); the certificate checks either.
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
    # The model's error folds into the game (docs/architecture.md, *Model error*): the river
    # may push ``model_error`` harder toward a bank, and the drifter must outrun it too.
    push = mission.a_push + mission.model_error
    center_speed = mission.a_max - mission.b_max - mission.model_error
    clock = time.perf_counter()
    V_shore = shore_times(
        targets.shore_sdf, window.u, window.v, push, grid.spacing,
        horizon=horizon, method=method, progress=lambda f: report(0.45 * f),
    )  # fmt: skip
    timings["v_shore_s"] = time.perf_counter() - clock

    safe = ~targets.shore_mask
    in_reach = safe & ~mission.beyond_reach()
    achieved, seconds = achieved_beaching_times(
        V_shore, targets.shore_sdf, window.u, window.v, push, grid.spacing,
        horizon=horizon, exited=mission.beyond_reach(),
    )  # fmt: skip
    certificate = _certificate(V_shore, achieved, in_reach, mission.shore_s, push, seconds)
    V_shore = np.minimum(V_shore, achieved)  # the repair: every achieved time is an upper bound
    timings["certificate_s"] = seconds
    report(0.5)

    clock = time.perf_counter()
    center_sdf = _safe_center(targets.center_sdf, V_shore, mission.shore_s, grid)
    V_center = min_time_to_reach(
        center_sdf, window.u, window.v, center_speed, grid.spacing,
        obstacle=targets.shore_sdf, horizon=horizon, method=method,
        progress=lambda f: report(0.5 + 0.4 * f),
    )  # fmt: skip
    timings["v_center_s"] = time.perf_counter() - clock
    target_region = (V_center <= mission.center_s) & safe
    report(0.9)

    clock = time.perf_counter()
    hx, hy = _heading_with_fallback(V_center, targets.shore_sdf, grid)
    danger_region = (V_shore <= mission.shore_s) & ~target_region
    feasibility = _feasibility(
        V_shore, V_center, danger_region, target_region, in_reach, targets.center_mask,
        mission, center_s=mission.center_s,
    )  # fmt: skip
    data = PolicyData(meta, V_shore, V_center, hx, hy, safe)
    timings["assembly_s"] = time.perf_counter() - clock
    report(1.0)
    return Policy(
        data, grid, targets, target_region, danger_region, feasibility, certificate, timings
    )


def _certificate(
    V_shore: np.ndarray,
    achieved: np.ndarray,
    in_reach: np.ndarray,
    shore_s: float,
    push: float,
    seconds: float,
) -> Certificate:
    """Count what the achieved beaching times say about the solver's ``V_shore``. Target
    cells are checked like any other: the motors are off there, so the current must not beach
    a drifter from one within ``shore_s`` unseen (:func:`_safe_center` keeps them clear)."""
    beaten = np.isfinite(achieved)
    with np.errstate(invalid="ignore"):
        excess = np.where(beaten, V_shore - achieved, 0.0)
    missed = in_reach & (achieved <= shore_s) & (V_shore > shore_s)
    return Certificate(
        cells_checked=int(np.count_nonzero(in_reach & (V_shore > 0))),
        violations=int(np.count_nonzero(beaten & is_violation(V_shore, achieved))),
        repaired_cells=int(np.count_nonzero(beaten)),
        worst_excess_s=float(excess.max()) if beaten.any() else 0.0,
        beachable_outside_danger=int(np.count_nonzero(missed)),
        strategies=STRATEGIES,
        push_m_s=push,
        seconds=seconds,
    )


def shore_times(
    shore_sdf: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    push: float,
    spacing: tuple[float, float],
    *,
    horizon: float,
    method: str = DEFAULT_METHOD,
    progress: Progress | None = None,
) -> np.ndarray:
    """``V_shore`` before the certificate: solved on the grid padded by :data:`SHORE_PAD`, cut
    back, capped at ``horizon`` and lowered by :func:`shore_lower_bound`, seconds.

    ``shore_sdf`` (m, ``≤ 0`` on ``T_shore``), ``u`` and ``v`` (m/s) are ``(ny, nx)`` arrays,
    ``push`` the push speed (m/s), ``spacing`` ``(dx, dy)`` (m).
    """
    pad = SHORE_PAD
    # The signed distance goes on linearly (a bank crossing the edge runs on straight, a bank
    # just beyond it stays there), the current as it is at the edge.
    with np.errstate(invalid="ignore"):  # an infinite distance extends to itself, not NaN
        sdf = np.pad(shore_sdf, pad, mode="reflect", reflect_type="odd")
    sdf = np.where(np.isnan(sdf), np.pad(shore_sdf, pad, mode="edge"), sdf)
    u_out, v_out = (np.pad(a, pad, mode="edge") for a in (u, v))
    V = min_time_to_reach(
        sdf, u_out, v_out, push, spacing, horizon=horizon, method=method, progress=progress
    )[pad:-pad, pad:-pad]
    local_speed = np.hypot(u, v) + push
    # "Not within the horizon" is a solver claim too: the margin applies to it as well.
    return shore_lower_bound(np.minimum(V, horizon), max(spacing), local_speed)


def shore_lower_bound(V: np.ndarray, cell_size: float, local_speed: np.ndarray) -> np.ndarray:
    """The solver's ``V_shore`` less :data:`SHORE_MARGIN`, seconds: the least of each cell and
    its four neighbours (0 on land), less the relative and the time terms.

    ``V`` is 0 on land, ``cell_size`` the larger grid spacing (m), ``local_speed`` is ``|w| +
    ā_push`` (m/s) per cell, like ``V``.
    """
    relative, cells = SHORE_MARGIN
    nearest = ndimage.grey_erosion(V, footprint=_FOUR, mode="nearest")
    margin = cells * cell_size / local_speed
    return np.where(V > 0, np.maximum(nearest * (1 - relative) - margin, 0.0), 0.0)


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


def _safe_center(
    center_sdf: np.ndarray, V_shore: np.ndarray, shore_s: float, grid: Grid
) -> np.ndarray:
    """Signed distance to the part of ``T_center`` outside the danger threshold.

    The target region is where the automaton switches the motors off (it takes precedence
    over ``D``), so a target drawn near a bank, or a lane that cuts a corner, would let a
    drifter stop where the current can beach it within ``shore_s``. ``V_center`` is solved to
    ``T_center ∩ {V_shore > shore_s}`` instead (the max of two signed distances is one of the
    intersection inside and at its edge)."""
    clear = V_shore > shore_s
    if not (clear & (center_sdf <= 0.0)).any():
        raise InvalidInput(
            f"no part of the centre target is clear of the danger region: every T_center cell "
            f"can be beached within shore_s = {shore_s:g} s; move the centre regions away from "
            "the banks or lower shore_s"
        )
    return np.maximum(center_sdf, mask_to_signed_distance(clear, grid.dx, grid.dy))


def _feasibility(
    V_shore: np.ndarray,
    V_center: np.ndarray,
    danger: np.ndarray,
    target: np.ndarray,
    safe: np.ndarray,
    center_mask: np.ndarray,
    mission: Mission,
    *,
    center_s: float,
) -> Feasibility:
    """``safe`` is the safe set within the reach; ``center_mask`` is ``T_center``."""
    danger = danger & safe  # bank cells are never an entry: the drifter is already beached
    motors_off = safe & ~danger  # drifting water and L, where the motors are off
    entry = ndimage.binary_dilation(motors_off, structure=_FOUR) & danger
    with np.errstate(invalid="ignore"):
        deficit = V_center - center_s - V_shore
    failing = entry & (deficit >= 0)  # inf - finite: L unreachable from there
    unreachable = failing & ~np.isfinite(V_center)
    finite = failing & ~unreachable
    labels, _ = ndimage.label(safe | center_mask, structure=_FOUR)
    joined = np.unique(labels[center_mask & (labels > 0)])
    cut_off = safe & ~np.isin(labels, joined)
    return Feasibility(
        failing=failing,
        cut_off=cut_off,
        danger_cells=int(danger.sum()),
        entry_cells=int(entry.sum()),
        failing_cells=int(failing.sum()),
        unreachable_cells=int(unreachable.sum()),
        worst_deficit_s=float(deficit[finite].max()) if finite.any() else 0.0,
        center_unreachable_cells=int((safe & ~np.isfinite(V_center)).sum()),
        places=_places(failing, np.where(failing, deficit, np.nan), mission),
    )


def _places(failing: np.ndarray, deficit: np.ndarray, mission: Mission) -> list[dict[str, Any]]:
    """Connected groups of failing cells, largest first, each at its worst cell."""
    labels, count = ndimage.label(failing, structure=_EIGHT)
    if not count:
        return []
    sizes = np.bincount(labels.ravel())[1:]
    grid = mission.grid
    regions = mission.geometry.regions
    places = []
    for k in np.argsort(-sizes, kind="stable")[:MAX_PLACES]:
        cells = labels == k + 1
        worst = np.where(cells, np.nan_to_num(deficit, nan=-np.inf, posinf=np.inf), -np.inf)
        j, i = np.unravel_index(int(np.argmax(worst)), worst.shape)
        x, y = grid.x0 + i * grid.dx, grid.y0 + j * grid.dy
        lon, lat = grid.to_lonlat(np.array(x), np.array(y))
        point = shapely.Point(x, y)
        nearest = min(regions, key=lambda r: regions[r].distance(point)) if regions else None
        finite = deficit[cells & np.isfinite(deficit)]
        places.append(
            {
                "cells": int(sizes[k]),
                "unreachable_cells": int((cells & np.isinf(deficit)).sum()),
                "worst_deficit_s": float(finite.max()) if finite.size else None,
                "lon": round(float(lon), 7),
                "lat": round(float(lat), 7),
                "region": nearest,
            }
        )
    return places
