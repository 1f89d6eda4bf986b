"""A mission ready to solve: geometry on its grid, path choices and one current per window.

This is the glue between a mission spec (the JSON form of :mod:`app.core.spec`, which the
database rows and the shipped scenarios both become) and :func:`app.core.policy.build_policy`:
:func:`build_mission` parses a spec's mission fields here and each window in
:mod:`app.core.window`. The spec module re-exports it, and sits above this one, so the two
import in one direction only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from app.core.checks import check_name
from app.core.errors import InvalidInput
from app.core.flow.tide import EPOCH_ZERO, parse_epoch, tidal_phase
from app.core.geometry import (
    MissionGeometry,
    PathChoice,
    PathTargets,
    parse_outline,
    project,
    rasterize,
)
from app.core.grid import Grid
from app.core.onboard.format import check_speeds
from app.core.reach import mask_to_signed_distance
from app.core.scenarios import Scenario
from app.core.window import (
    BankPoint,
    DepthPoint,
    TidalWindow,
    WindowTide,
    build_window,
    reach_cells,
    synthetic_flow,
)

__all__ = [
    "BankPoint",
    "DepthPoint",
    "Mission",
    "TidalWindow",
    "WindowTide",
    "build_mission",
    "check_model_error",
    "mission_grid",
    "own_labels",
    "reach_cells",
    "scenario_spec",
    "synthetic_flow",
]


def own_labels(choices: Sequence[Any], side: str) -> dict[str, list[str]]:
    """Per path choice (anything with ``name``, ``center`` and ``shore``), the labels of its
    ``side`` ("center" or "shore") regions that are not on that side for every choice: its
    own lane down the branch it must take ("center"), or the barriers and lanes of the branch
    it must not take ("shore")."""
    if not choices:
        return {}
    shared = set.intersection(*(set(getattr(c, side)) for c in choices))
    return {c.name: sorted(set(getattr(c, side)) - shared) for c in choices}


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


def _reach_bounds(
    mission: Mapping[str, Any], geometry: MissionGeometry
) -> tuple[float, float, float, float]:
    reach = mission.get("reach")
    if reach is None:
        return geometry.water.bounds
    return project(parse_outline(reach, name="modelled reach"), geometry.epsg).bounds


def mission_grid(
    mission: Mapping[str, Any], *, max_cells: int | None = None
) -> tuple[MissionGeometry, tuple[float, float, float, float], Grid]:
    """Parsed geometry, modelled rectangle (metres) and grid of a mission spec.

    Raises the geometry and grid errors (:class:`~app.core.errors.GridTooLarge` names the
    coarsest resolution that would fit ``max_cells``), and :class:`InvalidInput` for
    unusable speeds or thresholds.
    """
    check_name(mission.get("name"), "mission")
    a_max, b_max, _ = check_speeds(
        mission.get("a_max"), mission.get("b_max"), mission.get("a_push")
    )
    check_model_error(mission.get("model_error", 0.0), a_max, b_max)
    parse_epoch(mission.get("tidal_epoch", EPOCH_ZERO))
    for key in ("center_s", "shore_s"):
        value = mission.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise InvalidInput(f"{key} must be a positive number of seconds, got {value!r}")
    geometry = MissionGeometry.from_geojson(mission["water"], mission.get("regions"))
    reach = _reach_bounds(mission, geometry)
    grid = Grid.covering(
        reach,
        mission["resolution_m"],
        mission.get("padding_m", 0.0),
        geometry.epsg,
        max_cells=max_cells,
    )
    return geometry, reach, grid


def build_mission(
    mission: Mapping[str, Any],
    choices: Sequence[Mapping[str, Any]],
    windows: Sequence[Mapping[str, Any]],
    *,
    flow_files: Mapping[str, bytes] | None = None,
    max_cells: int | None = None,
) -> Mission:
    """The :class:`Mission` of a spec with the given path choices and tidal windows.

    A solve passes one choice and one window; the flow of every window given is computed.
    """
    geometry, reach, grid = mission_grid(mission, max_cells=max_cells)
    path_choices = {}
    for c in choices:
        name = check_name(c.get("name"), "path_choice")
        path_choices[name] = PathChoice(name, tuple(c["shore"]), tuple(c["center"]))
        geometry.targets(path_choices[name], grid)  # names unknown regions, empty targets
    unit_flows: dict[str, Any] = {}
    return Mission(
        name=mission["name"],
        geometry=geometry,
        reach=reach,
        grid=grid,
        path_choices=path_choices,
        windows=[
            build_window(w, geometry, grid, reach, flow_files or {}, unit_flows) for w in windows
        ],
        a_max=float(mission["a_max"]),
        b_max=float(mission["b_max"]),
        a_push=float(mission["a_push"]),
        center_s=float(mission["center_s"]),
        shore_s=float(mission["shore_s"]),
        model_error=float(mission.get("model_error", 0.0)),
        tidal_epoch=parse_epoch(mission.get("tidal_epoch", EPOCH_ZERO)),
    )


def check_model_error(model_error: Any, a_max: float, b_max: float) -> float:
    """The model error bound (m/s), checked: finite, ``≥ 0``, and small enough that the
    drifter still outruns wind plus model error (``b̄ + δ < ā``)."""
    if isinstance(model_error, bool) or not isinstance(model_error, int | float):
        raise InvalidInput(f"model_error must be a speed in m/s, got {model_error!r}")
    if not (np.isfinite(model_error) and model_error >= 0.0):
        raise InvalidInput(f"model_error must be a finite speed ≥ 0 m/s, got {model_error!r}")
    if not b_max + model_error < a_max:
        raise InvalidInput(
            f"b_max + model_error ({b_max} + {model_error} m/s) must be below a_max ({a_max} "
            "m/s): the drifter must outrun the wind and the model's error to reach the centre"
        )
    return float(model_error)


def scenario_spec(scenario: Any) -> dict[str, Any]:
    """A shipped :class:`~app.core.scenarios.Scenario` as ``{"mission", "choices",
    "windows"}`` specs: how the service seeds the demo, and what ``Mission.from_scenario``
    builds from."""
    flow = scenario.flow
    return {
        "mission": {
            "name": scenario.name,
            "water": scenario.water,
            "reach": scenario.reach,
            "regions": scenario.regions,
            "resolution_m": scenario.resolution,
            "padding_m": 0.0,
            "a_max": scenario.a_max,
            "b_max": scenario.b_max,
            "a_push": scenario.a_push,
            "model_error": scenario.model_error,
            "center_s": scenario.center_threshold,
            "shore_s": scenario.shore_threshold,
            "tidal_epoch": scenario.tidal_epoch,
        },
        "choices": [
            {"name": name, "shore": list(c["shore"]), "center": list(c["center"])}
            for name, c in scenario.path_choices.items()
        ],
        "windows": [
            {
                "name": w["name"],
                "validity": w.get("validity")
                or {"kind": "time_of_day", "start": w["start_s"], "end": w["end_s"]},
                "flow": {
                    "kind": "synthetic",
                    "discharge": flow["discharge"],
                    "tidal_amplitude": flow["tidal_amplitude"],
                    "phase": w["phase"],
                    "depth": flow["depth"],
                    "banks": flow["banks"],
                },
            }
            for w in scenario.tidal_windows
        ],
    }
