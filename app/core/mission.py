"""A mission ready to solve: geometry on its grid, path choices and one current per window.

This is the glue between the shipped scenarios (or, later, the database rows describing a
mission) and :func:`app.core.policy.build_policy`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from app.core.errors import InvalidFlow
from app.core.flow import ChannelDepth, StreamFlow, depth_from_points, stream_function_flow
from app.core.flow.tide import TidalDischarge, tidal_phase
from app.core.geometry import (
    MissionGeometry,
    PathChoice,
    PathTargets,
    parse_outline,
    project,
    rasterize,
)
from app.core.grid import Grid
from app.core.onboard.format import Validity
from app.core.reach import mask_to_signed_distance
from app.core.scenarios import Scenario

__all__ = [
    "BankPoint",
    "DepthPoint",
    "Mission",
    "TidalWindow",
    "WindowTide",
    "own_labels",
    "reach_cells",
    "synthetic_flow",
]


@dataclass(frozen=True)
class BankPoint:
    """A point on one land piece and its stream-function fraction (see stream_function_flow)."""

    lon: float
    lat: float
    fraction: float


@dataclass(frozen=True)
class DepthPoint:
    """A measured water depth (m) at a WGS84 position."""

    lon: float
    lat: float
    depth: float


@dataclass(frozen=True, eq=False)
class WindowTide:
    """How a synthetic window's current was made: ``u = unit_u·Q(phase)`` (m/s), ``Q`` the
    tidal discharge at the window's ``phase`` (degrees); ``key`` names the unit solve (depth,
    banks, depth model), so windows of one unit flow and one discharge can be joined through
    time (``driftnav simulate --through-tide``)."""

    unit_u: np.ndarray
    unit_v: np.ndarray
    discharge: TidalDischarge
    phase: float
    key: str


@dataclass(frozen=True, eq=False)
class TidalWindow:
    """A steady current and when it applies; ``tide`` says how a synthetic current was made
    (None for a current read from a flow file)."""

    name: str
    validity: Validity
    u: np.ndarray
    v: np.ndarray
    tide: WindowTide | None = None


def own_labels(choices: Sequence[Any], side: str) -> dict[str, list[str]]:
    """Per path choice (anything with ``name``, ``center`` and ``shore``), the labels of its
    ``side`` ("center" or "shore") regions that are not on that side for every choice: its
    own lane down the branch it must take ("center"), or the barriers and lanes of the branch
    it must not take ("shore")."""
    if not choices:
        return {}
    shared = set.intersection(*(set(getattr(c, side)) for c in choices))
    return {c.name: sorted(set(getattr(c, side)) - shared) for c in choices}


def reach_cells(grid: Grid, reach: tuple[float, float, float, float]) -> np.ndarray:
    """Cells whose centre lies in the modelled rectangle ``(xmin, ymin, xmax, ymax)``."""
    xmin, ymin, xmax, ymax = reach
    X, Y = grid.meshgrid()
    return (X >= xmin) & (X <= xmax) & (Y >= ymin) & (Y <= ymax)


def synthetic_flow(
    geometry: MissionGeometry,
    grid: Grid,
    reach: tuple[float, float, float, float],
    *,
    discharge: float,
    depth: float,
    banks: Sequence[BankPoint],
    depth_model: ChannelDepth | None = None,
    depth_points: Sequence[DepthPoint] = (),
) -> StreamFlow:
    """Stream-function current of the mission's water on ``grid`` (zero on land).

    The solve runs on the cells of the modelled rectangle ``reach`` (metres): the water enters
    and leaves where it crosses that rectangle's edges, and nowhere else. Without
    ``depth_model`` the depth is uniform ``depth`` (potential flow); with one, the depth per
    cell comes from the model (:class:`~app.core.flow.ChannelDepth`) on the reach's water;
    with ``depth_points`` instead, it is interpolated from them
    (:func:`~app.core.flow.depth_from_points`) and ``depth`` is not used.
    """
    inside = reach_cells(grid, reach)
    water = rasterize(geometry.water, grid) & inside
    rows = np.flatnonzero(inside.any(axis=1))
    cols = np.flatnonzero(inside.any(axis=0))
    if not water.any():
        raise InvalidFlow("the water outline covers no cell centre of the grid")
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    seeds = {}
    for bank in banks:
        x, y = grid.from_lonlat(bank.lon, bank.lat)
        row, col = (round(float(k)) for k in grid.fractional_index(x, y))
        if not (r0 <= row < r1 and c0 <= col < c1):
            raise InvalidFlow(
                f"bank point ({bank.lon}, {bank.lat}) lies outside the modelled reach; put it "
                "on the land next to the water"
            )
        seeds[(row - r0, col - c0)] = bank.fraction
    cells: float | np.ndarray | ChannelDepth = depth if depth_model is None else depth_model
    if depth_points:
        if depth_model is not None:
            raise InvalidFlow("give a depth model or depth points, not both")
        x, y = grid.from_lonlat(
            np.array([p.lon for p in depth_points]), np.array([p.lat for p in depth_points])
        )
        rows_, cols_ = grid.fractional_index(x, y)
        for k, p in enumerate(depth_points):
            if not (r0 - 0.5 <= rows_[k] <= r1 - 0.5 and c0 - 0.5 <= cols_[k] <= c1 - 0.5):
                raise InvalidFlow(
                    f"depth point {k} ({p.lon}, {p.lat}) lies outside the modelled reach"
                )
        cells = depth_from_points(
            water[r0:r1, c0:c1],
            grid.spacing,
            rows_ - r0,
            cols_ - c0,
            np.array([p.depth for p in depth_points], dtype=float),
        )
    block = stream_function_flow(water[r0:r1, c0:c1], grid.spacing, discharge, cells, seeds)
    u = np.zeros(grid.shape)
    v = np.zeros(grid.shape)
    u[r0:r1, c0:c1] = block.u
    v[r0:r1, c0:c1] = block.v
    psi = np.full((grid.ny + 1, grid.nx + 1), np.nan)
    psi[r0 : r1 + 1, c0 : c1 + 1] = block.psi
    cells = None
    if block.depth is not None:
        cells = np.full(grid.shape, np.nan)
        cells[r0:r1, c0:c1] = block.depth
    return StreamFlow(psi, u, v, grid.dx, grid.dy, cells, block.reference_depth)


@dataclass(frozen=True, eq=False)
class Mission:
    """Everything a policy build needs, in metres on the mission grid.

    Speeds are m/s: ``a_max`` the drifter's thrust, ``b_max`` the bound of the wind, ``a_push``
    the worst push toward a bank, ``model_error`` the bound of ``|w_true − w|`` between the real
    current and the modelled one, which the solves fold into the game
    (:func:`app.core.policy.build_policy`). ``tidal_epoch`` is the UNIX time (s) of tidal
    phase 0° (peak ebb discharge): :meth:`tidal_phase` of a clock time.
    """

    name: str
    geometry: MissionGeometry
    reach: tuple[float, float, float, float]
    grid: Grid
    path_choices: Mapping[str, PathChoice]
    windows: Sequence[TidalWindow]
    a_max: float
    b_max: float
    a_push: float
    center_s: float
    shore_s: float
    model_error: float = 0.0
    branches: Mapping[str, Any] = field(default_factory=dict)
    tidal_epoch: float = 0.0
    launch: tuple[tuple[float, float], tuple[float, float]] | None = None

    @cached_property
    def _beyond(self) -> np.ndarray:
        beyond = ~reach_cells(self.grid, self.reach)
        beyond.flags.writeable = False
        return beyond

    def beyond_reach(self) -> np.ndarray:
        """Cells outside the modelled rectangle, past the open ends of the channel: a drifter
        there has left the reach (the grid's snapped edges may add a row or column of them)."""
        return self._beyond

    def targets(self, choice: PathChoice, window: TidalWindow | None = None) -> PathTargets:
        """``T_shore`` and ``T_center`` of a path choice on the mission grid.

        Cells past the open ends of the reach are not shore: drifting out of the reach is not
        beaching, so neither ``V_shore`` nor the fallback heading may treat them as a bank.
        Given the ``window``'s current, the cells past an *outflow* end join ``T_center``:
        leaving the reach downstream completes the passage (the branch not taken is closed by
        shore regions), so a drifter near the end is not asked to turn back for the centre.
        """
        targets = self.geometry.targets(choice, self.grid)
        beyond = self.beyond_reach()
        far = float(np.hypot(self.grid.nx * self.grid.dx, self.grid.ny * self.grid.dy))
        shore_sdf = np.where(beyond, far, targets.shore_sdf)
        center_sdf = targets.center_sdf
        if window is not None:
            exits = _outflow_cells(beyond, shore_sdf > 0, window.u, window.v)
            if exits.any():
                exit_sdf = mask_to_signed_distance(exits, self.grid.dx, self.grid.dy)
                center_sdf = np.minimum(center_sdf, exit_sdf)
        return dataclasses.replace(targets, shore_sdf=shore_sdf, center_sdf=center_sdf)

    def hazard(self) -> np.ndarray:
        """Cells where a drifter is beached: land within the reach, and regions that are shore
        for every path choice (the banks; a barrier drawn to close one branch is no hazard)."""
        shared = set.intersection(*(set(c.shore) for c in self.path_choices.values()))
        land = ~rasterize(self.geometry.water, self.grid) & ~self.beyond_reach()
        if not shared:
            return land
        return land | rasterize(self.geometry.union(sorted(shared)), self.grid)

    def branch_masks(self) -> dict[str, np.ndarray]:
        """Cells of each branch region, by branch (path choice) name."""
        return {name: rasterize(geom, self.grid) for name, geom in self.branches.items()}

    def lane_masks(self) -> dict[str, np.ndarray]:
        """Cells of each path choice's own lane: its centre regions that are not a centre of
        every choice (the lane down the branch it must take). A mission drawn in the planner
        has no branch polygons; this is how its branches are told apart (the fleet summary's
        ``branch_reached`` uses the same regions)."""
        lanes = own_labels(list(self.path_choices.values()), "center")
        return {
            name: rasterize(self.geometry.union(labels), self.grid)
            for name, labels in lanes.items()
        }

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, *, resolution: float | None = None, max_cells: int | None = None
    ) -> Mission:
        """Project a shipped scenario and compute its synthetic current for every window."""
        from app.core.spec import build_mission, scenario_spec  # spec builds on this module

        spec = scenario_spec(scenario)
        if resolution is not None:
            spec["mission"]["resolution_m"] = resolution
        mission = build_mission(**spec, max_cells=max_cells)
        return dataclasses.replace(
            mission,
            branches={
                name: project(parse_outline(f), mission.geometry.epsg)
                for name, f in scenario.branches.items()
            },
            launch=_launch_line(scenario.launch, mission.grid),
        )

    def tidal_phase(self, unix_time: float) -> float:
        """Tidal phase, degrees in ``[0, 360)``, at UNIX time ``unix_time`` (s)."""
        return tidal_phase(unix_time, self.tidal_epoch)

    def window(self, name: str) -> TidalWindow:
        for window in self.windows:
            if window.name == name:
                return window
        raise KeyError(f"unknown tidal window {name!r}; known: {[w.name for w in self.windows]}")


def _outflow_cells(
    beyond: np.ndarray, safe: np.ndarray, u: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """Cells past the reach's edge that safe water next to them flows into.

    Where the snapped grid ends at the reach's edge (no cell centre lies past it there), the
    safe cells on the grid's edge whose current leaves the grid stand in for them: otherwise
    whether an outflow end completes the passage would depend on how the reach falls on the
    cells.
    """
    inside = safe & ~beyond
    leaving = np.zeros_like(beyond)
    leaving[0] |= v[0] < 0
    leaving[-1] |= v[-1] > 0
    leaving[:, 0] |= u[:, 0] < 0
    leaving[:, -1] |= u[:, -1] > 0
    exits = inside & leaving
    # (neighbour offset, velocity component pointing from the water cell towards it)
    for shift, axis, component, sign in (
        (1, 0, v, 1), (-1, 0, v, -1), (1, 1, u, 1), (-1, 1, u, -1),
    ):  # fmt: skip
        towards = np.roll(inside & (sign * component > 0), shift, axis=axis)
        wrapped = [slice(None), slice(None)]
        wrapped[axis] = 0 if shift > 0 else -1  # np.roll's wrap-around row or column
        towards[tuple(wrapped)] = False
        exits |= beyond & towards
    return exits


def _launch_line(feature: Mapping[str, Any], grid: Grid) -> tuple[tuple[float, float], ...]:
    (lon0, lat0), (lon1, lat1) = feature["geometry"]["coordinates"][:2]
    x, y = grid.from_lonlat(np.array([lon0, lon1]), np.array([lat0, lat1]))
    return (float(x[0]), float(y[0])), (float(x[1]), float(y[1]))
