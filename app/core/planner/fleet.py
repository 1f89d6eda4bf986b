"""The planner's fleet rollouts on a mission: its configuration from a request, the current
through the tide, the launch line's check, the robustness margin and the rollout as GeoJSON
(:mod:`app.core.planner`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import shapely

from app.core.errors import InvalidInput
from app.core.flow.tide import TidalDischarge, format_epoch, tidal_phase
from app.core.grid import Grid
from app.core.mission import Mission, TidalWindow, reach_cells
from app.core.planner.maps import DECIMALS
from app.core.simulate import (
    THROUGH_TIDE_LEAD_S,
    FleetConfig,
    FleetResult,
    Margin,
    TideCurrent,
    in_mask,
    robustness_margin,
    simulate_fleet,
)

__all__ = [
    "OUTCOMES",
    "check_launch",
    "fleet_config",
    "fleet_geojson",
    "mission_margin",
    "simulate_mission",
    "through_tide_start",
    "through_tide_summary",
    "tide_current",
]


OUTCOMES = ("reached", "beached", "exited", "timeout")
"""A simulated drifter's end: reached its own branch lane (and was not beached), beached,
left the reach without reaching it, or still in the reach when the time ran out."""


# -- fleet rollouts -----------------------------------------------------------------------


def simulate_mission(
    mission: Mission,
    window: TidalWindow,
    policies: Mapping[str, Any],
    config: FleetConfig,
    *,
    controlled: bool = True,
    tide: TideCurrent | None = None,
) -> FleetResult:
    """:func:`simulate_fleet` on a mission: its hazard cells, the cells past its open ends,
    and its branches — the scenario's branch polygons when it has them (``driftnav simulate``),
    otherwise each path choice's own lane (:meth:`Mission.lane_masks`, what the fleet
    summary judges ``branch_reached`` by). Through the tide (``config.through_tide``),
    ``policies`` maps each path choice to every window's policy file and ``tide`` is
    :func:`tide_current`."""
    branches = mission.branch_masks() if mission.branches else mission.lane_masks()
    return simulate_fleet(
        mission.grid, window.u, window.v, policies, mission.hazard(), branches, config,
        beyond=mission.beyond_reach(), controlled=controlled, tide=tide,
    )  # fmt: skip


def mission_margin(
    mission: Mission,
    window: TidalWindow,
    policies: Mapping[str, Any],
    config: FleetConfig,
    *,
    tide: TideCurrent | None = None,
) -> Margin:
    """:func:`~app.core.simulate.robustness_margin` of a fleet on a mission (the hazard,
    open ends and branches :func:`simulate_mission` uses)."""
    branches = mission.branch_masks() if mission.branches else mission.lane_masks()
    return robustness_margin(
        mission.grid, window.u, window.v, policies, mission.hazard(), branches, config,
        beyond=mission.beyond_reach(), tide=tide,
    )  # fmt: skip


def tide_current(mission: Mission, start: float) -> TideCurrent:
    """The mission's current through the tide from UNIX time ``start``: the one unit flow of
    its synthetic windows times their tidal discharge, ``Q`` of time from the mission's epoch.

    Raises
    ------
    InvalidInput
        A window's current is read from a flow file (it is not a discharge times a unit
        flow), or windows differ in unit flow (depth, banks, depth model) or discharge.
    """
    first = None
    for window in mission.windows:
        if window.tide is None:
            raise InvalidInput(
                f"window {window.name!r} takes its current from a flow file: through the tide "
                "the current must be the synthetic one scaled by the tidal discharge"
            )
        first = first or window
        if window.tide.key != first.tide.key:
            raise InvalidInput(
                f"windows {first.name!r} and {window.name!r} have different synthetic flows "
                "(depth, banks or depth model): through the tide the current must be one unit "
                "flow scaled by the discharge"
            )
        a, b = window.tide.discharge, first.tide.discharge
        if (a.mean, a.amplitude) != (b.mean, b.amplitude):
            raise InvalidInput(
                f"windows {first.name!r} and {window.name!r} have different tidal discharges "
                f"({b.mean:g} ± {b.amplitude:g} and {a.mean:g} ± {a.amplitude:g} m³/s)"
            )
    if first is None:
        raise InvalidInput(f"mission {mission.name!r} has no tidal window")
    tide = first.tide.discharge
    discharge = TidalDischarge(tide.mean, tide.amplitude, t0=mission.tidal_epoch)
    return TideCurrent(first.tide.unit_u, first.tide.unit_v, discharge, float(start))


def through_tide_summary(
    mission: Mission, window: TidalWindow, tide: TideCurrent, switches: Mapping[str, Any]
) -> dict[str, Any]:
    """What a through-tide run's answer says of the tide and of the policy switches
    (``switches``: the controlled run's ``metrics()["policy_switches"]``); the CLI's JSON
    and the API's answer alike."""
    return {
        "start_utc": format_epoch(tide.start),
        "start_phase_deg": tidal_phase(tide.start, mission.tidal_epoch),
        "tidal_epoch": format_epoch(mission.tidal_epoch),
        "start_window": window.name,
        "windows": [w.name for w in mission.windows],
        "switches": switches["count"],
        "switch_times_s": switches["times_s"],
        "switched": [list(pair) for pair in switches["windows"]],
    }


def through_tide_start(
    mission: Mission, window: TidalWindow, lead_s: float = THROUGH_TIDE_LEAD_S
) -> float:
    """UNIX time to start a through-tide run in ``window``: ``lead_s`` before its tidal-phase
    range ends (in the first cycle after the mission's epoch), so the drifters switch to the
    next window's policy ``lead_s`` into the run.

    Raises
    ------
    InvalidInput
        The window is not valid by tidal phase, or over the whole cycle (it never ends).
    """
    validity = window.validity
    if validity.kind != "tidal_phase":
        raise InvalidInput(
            f"window {window.name!r} is valid by {validity.kind}: a through-tide run starts from "
            "a tidal_phase window's end"
        )
    if validity.start == validity.end:
        raise InvalidInput(
            f"window {window.name!r} is valid over the whole tidal cycle: no policy switch "
            "would ever happen"
        )
    return TideCurrent.start_before_end(validity.end, mission.tidal_epoch, lead_s)


def check_launch(
    mission: Mission, launch: Sequence[Sequence[float]]
) -> tuple[tuple[float, float], tuple[float, float]]:
    """The launch line ``[[lon, lat], [lon, lat]]`` in metres, if it lies in open water of the
    reach (not on land, a bank region or past the open ends); else :class:`InvalidInput`
    naming the point or saying the line crosses land."""
    grid = mission.grid
    free = reach_cells(grid, mission.reach) & ~mission.hazard()
    ends = []
    for k, point in enumerate(launch):
        lon, lat = (float(c) for c in point)
        if not (math.isfinite(lon) and math.isfinite(lat) and abs(lon) <= 180 and abs(lat) <= 90):
            raise InvalidInput(f"launch point {k + 1} must be a finite [lon, lat], got {point!r}")
        x, y = grid.from_lonlat(lon, lat)
        if not in_mask(grid, free, np.array([[float(x), float(y)]]))[0]:
            raise InvalidInput(
                f"launch point {k + 1} ({lon:.6f}, {lat:.6f}) is not in open water of mission "
                f"{mission.name!r}: put both ends of the launch line in the river, off the banks"
            )
        ends.append((float(x), float(y)))
    (xa, ya), (xb, yb) = ends
    s = np.linspace(0.0, 1.0, max(2, math.ceil(math.hypot(xb - xa, yb - ya) / grid.dx) + 1))
    along = np.column_stack([xa + s * (xb - xa), ya + s * (yb - ya)])
    if not in_mask(grid, free, along).all():
        raise InvalidInput(
            "the launch line crosses land or a bank region between its two points; draw it "
            "across open water"
        )
    return ends[0], ends[1]


def _outcome(result: FleetResult, d: int) -> str:
    if result.beached[d]:
        return "beached"
    if result.branch[d] == result.paths[d]:
        return "reached"
    return "exited" if math.isfinite(result.exit_time[d]) else "timeout"


def fleet_geojson(result: FleetResult, grid: Grid, *, tolerance_m: float | None = None) -> dict:
    """Per drifter: its path choice, outcome and track as LineString segments by mode.

    Each segment runs between fixes with the motors in one mode (``"drift"`` or
    ``"actuate"``, the mode of the interval after each fix); consecutive segments share the
    fix where the mode changed. Tracks end at the last fix inside the reach (a beached
    drifter's at its first fix ashore) and are simplified to within ``tolerance_m`` (default
    half a cell) so a long rollout stays a small document.

    Returns ``{"drifters": [...], "trajectories": FeatureCollection}``; each feature has the
    properties ``drifter`` (launch index), ``path_choice`` and ``mode``.
    """
    tolerance = grid.dx / 2 if tolerance_m is None else tolerance_m
    drifters, features = [], []
    positions, acting = result.positions, result.actuating
    for d, path in enumerate(result.paths):
        track = positions[:, d, :]
        keep = np.isfinite(track).all(axis=1)
        last = int(np.flatnonzero(keep)[-1]) if keep.any() else -1
        if result.beached[d] and last > 0:  # a beached drifter's position repeats: trim
            same = np.all(track[: last + 1] == track[last], axis=1)
            last = int(np.flatnonzero(~same)[-1]) + 1 if (~same).any() else 0
        segments = 0
        start = 0
        while 0 <= start < last:
            mode = bool(acting[start, d])
            end = start + 1
            while end < last and bool(acting[end, d]) == mode:
                end += 1
            piece = track[start : end + 1]
            line = shapely.simplify(shapely.linestrings(piece), tolerance)
            xy = shapely.get_coordinates(line)
            lon, lat = grid.to_lonlat(xy[:, 0], xy[:, 1])
            coordinates = [
                [round(float(a), DECIMALS), round(float(b), DECIMALS)]
                for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat), strict=True)
            ]
            features.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "LineString", "coordinates": coordinates},
                    "properties": {
                        "drifter": d,
                        "path_choice": path,
                        "mode": "actuate" if mode else "drift",
                    },
                }
            )
            segments += 1
            start = end
        exit_time = result.exit_time[d]
        drifters.append(
            {
                "drifter": d,
                "path_choice": path,
                "outcome": _outcome(result, d),
                "branch": result.branch[d],
                "exit_time_s": float(exit_time) if math.isfinite(exit_time) else None,
                "motors_off_fraction": float(result.motors_off_fraction[d]),
                "segments": segments,
            }
        )
    return {
        "drifters": drifters,
        "trajectories": {"type": "FeatureCollection", "features": features},
    }


def fleet_config(
    mission: Mission,
    launch: tuple[tuple[float, float], tuple[float, float]],
    counts: Mapping[str, int],
    *,
    seed: int,
    duration_s: float,
    disturbance: str = "constant",
    wind_speed: float | None = None,
    current_error: float = 0.0,
    gps_sigma: float = 2.0,
    control_period: float = 2.0,
    actuator_response: float = 0.0,
    through_tide: bool = False,
) -> FleetConfig:
    """The :class:`FleetConfig` of a planner's request: the mission's thrust, the drifters
    per path choice (choices given 0 are left out), ``duration_s`` of simulated time, and the
    stress options (:mod:`app.core.simulate`): ``wind_speed`` m/s (None: the mission's design
    ``b̄``), ``current_error``, ``gps_sigma`` m, ``control_period`` s (integration steps of at
    most 1 s), ``actuator_response`` s and ``through_tide``."""
    return FleetConfig(
        assignments={name: int(n) for name, n in counts.items() if int(n) > 0},
        launch=launch,
        a_max=mission.a_max,
        b_max=mission.b_max if wind_speed is None else wind_speed,
        disturbance=disturbance,
        seed=seed,
        gps_sigma=gps_sigma,
        fix_interval=control_period,
        dt=min(1.0, control_period),
        max_time=duration_s,
        current_error=current_error,
        actuator_response=actuator_response,
        through_tide=through_tide,
    )
