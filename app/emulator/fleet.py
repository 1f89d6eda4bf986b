"""The emulated drifters' river and on-board computers, stepped one GPS fix at a time.

The mission is rebuilt from the JSON the REST API serves (:func:`mission_from_api`, through
:func:`app.core.spec.build_mission`), so the current is the one the server solved the policies
in. :class:`Fleet` moves the drifters as :func:`app.core.simulate.simulate_fleet` does (RK4
drift in the current of the tidal window in force, the disturbance, full thrust along the
policy heading while actuating, beached in the hazard cells, gone past the open ends), with
two differences that make it a stand-in for firmware rather than a Monte Carlo tool:

- each drifter's controller runs on the policy files *it* downloaded, the one in force picked
  from the UTC time of the fix (:func:`~app.core.onboard.select_at`): its time of day, or its
  tidal phase from the mission's ``tidal_epoch`` (the manifest's tidal reference);
- the current follows the tide continuously (:meth:`Tide.flow_at`, the discharge at the middle
  of each fix interval) when the windows are tidal-phase windows of one synthetic flow, as
  ``driftnav simulate --through-tide`` does; otherwise it is the steady current of the window
  in force;
- it reads its position as firmware does: the reported lon/lat (rounded to the microdegree of
  the DN1 line), projected with the on-board UTM code and averaged with the previous fix.

That is what the server replays when it derives events, so an emulated drifter's reported
mode always agrees with the reference controller.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np

from app.core.errors import InvalidInput
from app.core.fixes import Fix
from app.core.flow.tide import EPOCH_ZERO
from app.core.mission import Mission, TidalWindow, reach_cells
from app.core.onboard import Controller, Mode, OnboardPolicy, select_at
from app.core.onboard.utm import utm_forward
from app.core.planner import tide_current
from app.core.scenarios import get_scenario
from app.core.simulate import (
    FleetConfig,
    TideCurrent,
    disturbance,
    in_mask,
    interleave_paths,
    rk4_step,
)
from app.core.spec import build_mission
from app.emulator.errors import EmulatorError

__all__ = [
    "BATTERY_EMPTY_V",
    "BATTERY_FULL_V",
    "DRAIN_V_PER_H",
    "SHA_PREFIX",
    "Fleet",
    "Line",
    "Tide",
    "launch_line",
    "mission_from_api",
    "upstream_launch",
]

Line = tuple[tuple[float, float], tuple[float, float]]

SPEC_FIELDS = (
    "name", "water", "reach", "resolution_m", "padding_m",
    "a_max", "b_max", "a_push", "model_error", "center_s", "shore_s",
)  # fmt: skip
"""The fields of ``GET /missions/{id}`` that make a mission spec (with its regions), besides
``tidal_epoch`` (the UNIX epoch from a server that serves none)."""

SHA_PREFIX = 12
"""Hex digits of the policy's SHA-256 each fix reports."""

BATTERY_FULL_V = 12.6
BATTERY_EMPTY_V = 10.5
DRAIN_V_PER_H = {Mode.DRIFT: 0.05, Mode.ACTUATE: 1.2}
"""Battery model: a 3-cell pack from full, draining faster with the motors on, V per hour."""

UPSTREAM_INSET = 0.05
"""Distance of an upstream launch line from the reach's inflow edge, as a fraction of the
reach's extent along the flow."""

_MICRO = 1_000_000


def mission_from_api(
    mission: Mapping[str, Any],
    regions: Mapping[str, Any],
    choices: Sequence[Mapping[str, Any]],
    windows: Sequence[Mapping[str, Any]],
) -> Mission:
    """The core :class:`Mission` of the API's JSON: ``GET /missions/{id}``, ``…/regions``
    (FeatureCollection), ``…/path-choices`` and ``…/windows``.

    Raises
    ------
    EmulatorError
        No tidal window, a window whose current is a flow file (only synthetic currents are
        rebuilt here), or windows of both validity kinds (a clock selects on one cycle).
    """
    name = mission.get("name")
    if not windows:
        raise EmulatorError(f"mission {name!r} has no tidal window: there is no current to run")
    for window in windows:
        kind = window["flow"].get("kind")
        if kind != "synthetic":
            raise EmulatorError(
                f"tidal window {window['name']!r} of mission {name!r} takes its current from a "
                f"{kind!r} flow; the emulator supports synthetic currents only"
            )
    kinds = {w["validity"]["kind"] for w in windows}
    if len(kinds) > 1:
        raise EmulatorError(
            f"the tidal windows of mission {name!r} are valid by {sorted(kinds)}; the emulator "
            "selects them from one clock, so all must be time_of_day or all tidal_phase"
        )
    spec = {key: mission[key] for key in SPEC_FIELDS} | {
        "regions": regions,
        "tidal_epoch": mission.get("tidal_epoch", EPOCH_ZERO),
    }
    return build_mission(
        spec,
        [{"name": c["name"], "shore": c["shore"], "center": c["center"]} for c in choices],
        [{"name": w["name"], "validity": w["validity"], "flow": w["flow"]} for w in windows],
    )


class _InForce:
    """A window in the shape :func:`select_policy` reads (``meta.validity``), so the current
    and the policies follow one rule for which window is in force."""

    __slots__ = ("meta",)

    def __init__(self, window: TidalWindow) -> None:
        self.meta = window


class Tide:
    """The current at a UNIX time.

    :meth:`at` is the mission's window in force then (by UTC time of day, or tidal phase from
    the mission's epoch). :meth:`flow_at` is the current the drifters move in: when every
    window is valid by tidal phase and they share one synthetic unit flow and discharge (the
    shipped scenarios), the current through the tide, ``unit·Q(t)``
    (:func:`~app.core.planner.tide_current`), continuous as the real river's; otherwise the
    window's steady current. ``continuous`` says which.
    """

    def __init__(self, mission: Mission) -> None:
        self._windows = [_InForce(w) for w in mission.windows]
        self.tidal_epoch = mission.tidal_epoch
        self.continuous: TideCurrent | None = None
        if mission.windows and all(w.validity.kind == "tidal_phase" for w in mission.windows):
            try:
                self.continuous = tide_current(mission, 0.0)  # t is the UNIX time itself
            except InvalidInput:  # a flow file, or windows of different flows
                self.continuous = None

    def at(self, unix_time: float) -> TidalWindow:
        return select_at(self._windows, unix_time, self.tidal_epoch).meta

    def flow_at(self, unix_time: float) -> TidalWindow:
        """The window in force with the current of ``unix_time`` (through the tide when
        ``continuous``)."""
        window = self.at(unix_time)
        if self.continuous is None:
            return window
        u, v = self.continuous.field(unix_time)
        return TidalWindow(window.name, window.validity, u, v, window.tide)


def _free_water(mission: Mission) -> np.ndarray:
    return reach_cells(mission.grid, mission.reach) & ~mission.hazard()


def _in_free_water(mission: Mission, line: Line) -> bool:
    (xa, ya), (xb, yb) = line
    s = np.linspace(0.0, 1.0, 25)
    points = np.column_stack([xa + s * (xb - xa), ya + s * (yb - ya)])
    return bool(in_mask(mission.grid, _free_water(mission), points).all())


def launch_line(mission: Mission, current: TidalWindow) -> tuple[Line, str]:
    """Where the drifters are put in the water, metres, and where that line came from.

    A shipped scenario of the mission's name (the demo) brings its own launch line, used when
    it lies in free water of this mission (``"scenario"``); any other mission gets
    :func:`upstream_launch` in ``current`` (``"upstream"``).
    """
    try:
        scenario = get_scenario(mission.name)
    except KeyError:
        scenario = None
    if scenario is not None:
        (lon0, lat0), (lon1, lat1) = scenario.launch["geometry"]["coordinates"][:2]
        x, y = mission.grid.from_lonlat(np.array([lon0, lon1]), np.array([lat0, lat1]))
        line = ((float(x[0]), float(y[0])), (float(x[1]), float(y[1])))
        if _in_free_water(mission, line):
            return line, "scenario"
    return upstream_launch(mission, current), "upstream"


def upstream_launch(mission: Mission, current: TidalWindow) -> Line:
    """A line across the channel at the upstream end of the reach, metres.

    The upstream end is the edge of the modelled rectangle through which the most water
    enters (the sum of the inward speed over its free water cells). The line spans the middle
    half of the longest stretch of inflowing water along that edge, away from the banks, and
    lies :data:`UPSTREAM_INSET` of the reach's extent along the flow inside the edge.

    Raises
    ------
    EmulatorError
        No water enters the reach, or the line would cross land or a bank region.
    """
    grid, free = mission.grid, _free_water(mission)
    inside = reach_cells(grid, mission.reach)
    rows, cols = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
    r0, r1, c0, c1 = rows[0], rows[-1], cols[0], cols[-1]
    xs, ys, u, v = grid.xs, grid.ys, current.u, current.v
    span_x, span_y = xs[c0 : c1 + 1], ys[r0 : r1 + 1]
    # edge: (free cells along it, inward speed, along-edge coordinates, edge coordinate,
    # inward normal, extent along it)
    edges = [
        (free[r0, c0 : c1 + 1], v[r0, c0 : c1 + 1], span_x, ys[r0], (0, 1), ys[r1] - ys[r0]),
        (free[r1, c0 : c1 + 1], -v[r1, c0 : c1 + 1], span_x, ys[r1], (0, -1), ys[r1] - ys[r0]),
        (free[r0 : r1 + 1, c0], u[r0 : r1 + 1, c0], span_y, xs[c0], (1, 0), xs[c1] - xs[c0]),
        (free[r0 : r1 + 1, c1], -u[r0 : r1 + 1, c1], span_y, xs[c1], (-1, 0), xs[c1] - xs[c0]),
    ]
    inflow = [float(np.where(ok & (w > 0), w, 0.0).sum()) for ok, w, *_ in edges]
    if max(inflow) <= 0:
        raise EmulatorError(
            f"no water enters mission {mission.name!r}'s reach in window {current.name!r}: "
            "there is no upstream end to launch the drifters from"
        )
    ok, w, along, at, (nx, ny), extent = edges[int(np.argmax(inflow))]
    a, b = _longest_run(ok & (w > 0))
    quarter = (b - a) / 4
    ends = np.interp([a + quarter, b - quarter], np.arange(along.size), along)
    inset = at + UPSTREAM_INSET * extent * (nx + ny)  # the normal has one non-zero component
    if nx:
        line = ((float(inset), float(ends[0])), (float(inset), float(ends[1])))
    else:
        line = ((float(ends[0]), float(inset)), (float(ends[1]), float(inset)))
    if not _in_free_water(mission, line):
        raise EmulatorError(
            f"a launch line across the upstream end of mission {mission.name!r} would cross "
            "land or a bank region; the channel there is too narrow or winding"
        )
    return line


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """First and last index of the longest run of True in a 1-D mask with at least one."""
    padded = np.concatenate([[0], mask.astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    starts, stops = edges[::2], edges[1::2]
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k] - 1)


class Fleet:
    """The emulated drifters: true positions, controller state, battery, outcome.

    Parameters
    ----------
    mission : Mission
    config : FleetConfig
        Assignments, launch line, speeds, disturbance, seed, GPS noise and fix interval; the
        drifters are launched in :func:`interleave_paths` order at sorted uniform positions
        along the line, as :func:`~app.core.simulate.simulate_fleet` launches them.

    Attributes
    ----------
    paths : list of str
        Path choice per drifter, in launch order.
    exited, beached : ndarray of bool, shape (n,)
        Left the reach (past its open ends or off the grid) / entered a hazard cell.
    branch : list of str or None
        The own-branch lane (:meth:`Mission.lane_masks`) the drifter's latest fix in any such lane
        fell in: judged at the reported positions, as the server's fleet summary does.
    """

    def __init__(self, mission: Mission, config: FleetConfig) -> None:
        self.config = config
        self.grid = mission.grid
        self.tidal_epoch = mission.tidal_epoch
        self.paths = interleave_paths(config.assignments)
        n = len(self.paths)
        rng = np.random.default_rng(config.seed)
        along = np.sort(rng.uniform(0.0, 1.0, n))
        (xa, ya), (xb, yb) = config.launch
        self.pos = np.column_stack([xa + along * (xb - xa), ya + along * (yb - ya)])
        self.hazard = mission.hazard()
        self.beyond = mission.beyond_reach()
        self.lanes = mission.lane_masks()
        self.wind = disturbance(config, self.grid, self.hazard, n, rng)
        self.noise = np.random.default_rng(config.seed + 1)
        self.steps = max(1, round(config.fix_interval / config.dt))
        self.modes = [Mode.DRIFT] * n
        self._controllers: list[Controller | None] = [None] * n  # from the first fix on
        self.heading = np.zeros((n, 2))
        self.exited = np.zeros(n, bool)
        self.beached = np.zeros(n, bool)
        self.branch: list[str | None] = [None] * n
        self.battery = np.full(n, BATTERY_FULL_V)
        self.sent = [0] * n
        self._previous: list[tuple[float, float] | None] = [None] * n

    @property
    def running(self) -> np.ndarray:
        """Drifters still moving down the reach, shape (n,)."""
        return ~self.exited & ~self.beached

    def take_fixes(
        self, unix_time: float, policies: Sequence[Sequence[OnboardPolicy]]
    ) -> list[Fix | None]:
        """Each drifter's GPS fix at ``unix_time`` and its controller's step on it.

        Parameters
        ----------
        unix_time : float
            Emulated UTC time of the fix, seconds since 1970.
        policies : sequence (one per drifter) of sequences of OnboardPolicy
            The policies each drifter downloaded.

        Returns
        -------
        list of Fix or None
            None for drifters that have left the reach; beached ones keep reporting where
            they lie, as a stranded drifter keeps phoning home.
        """
        gps = self.pos + self.noise.normal(0.0, self.config.gps_sigma, self.pos.shape)
        lon, lat = self.grid.to_lonlat(gps[:, 0], gps[:, 1])
        when = datetime.fromtimestamp(unix_time, UTC)
        lanes = {name: in_mask(self.grid, lane, gps) for name, lane in self.lanes.items()}
        fixes: list[Fix | None] = []
        for d in range(len(self.paths)):
            if self.exited[d]:
                fixes.append(None)
                continue
            self.branch[d] = next((n for n, hit in lanes.items() if hit[d]), self.branch[d])
            here = (round(float(lon[d]) * _MICRO) / _MICRO, round(float(lat[d]) * _MICRO) / _MICRO)
            policy = select_at(policies[d], unix_time, self.tidal_epoch)
            epsg = policy.meta.grid.epsg
            x, y = utm_forward(*here, epsg)
            if self._previous[d] is not None:  # the paper's 2-element moving average
                xp, yp = utm_forward(*self._previous[d], epsg)
                x, y = 0.5 * (xp + x), 0.5 * (yp + y)
            self._previous[d] = here
            controller = self._controllers[d] or Controller(policy)
            controller.policy = policy  # the window in force; the held bearing carries over
            self._controllers[d] = controller
            self.modes[d], heading = controller.step((x, y), self.modes[d], t=unix_time)
            if heading is not None:  # given exactly while actuating
                self.heading[d] = heading
            fixes.append(
                Fix(
                    t=when,
                    lat=here[1],
                    lon=here[0],
                    mode=self.modes[d].value,
                    seq=self.sent[d],
                    policy_sha=policy.id[:SHA_PREFIX],
                    battery_v=round(float(self.battery[d]), 3),
                )
            )
            self.sent[d] += 1
        return fixes

    def advance(self, t: float, current: TidalWindow) -> None:
        """Move the running drifters over one fix interval from ``t`` (emulated seconds since
        the start) in ``current``, motors as the last fixes left them."""
        config, grid = self.config, self.grid
        running = self.running
        on = np.array([m is Mode.ACTUATE for m in self.modes]) & running
        thrust = np.where(on[:, None], config.a_max * self.heading, 0.0)
        dt = config.fix_interval / self.steps
        for s in range(self.steps):
            moved = rk4_step(
                grid, current.u, current.v, self.pos, thrust, self.wind, t + s * dt, dt
            )
            self.pos = np.where(running[:, None], moved, self.pos)
            gone = running & (
                ~np.isfinite(self.pos).all(axis=1) | in_mask(grid, self.beyond, self.pos)
            )
            self.exited |= gone
            running &= ~gone
            hit = running & in_mask(grid, self.hazard, self.pos)
            self.beached |= hit
            running &= ~hit
        drain = np.array([DRAIN_V_PER_H[m] for m in self.modes]) * config.fix_interval / 3600.0
        self.battery = np.maximum(self.battery - np.where(self.exited, 0.0, drain), BATTERY_EMPTY_V)
