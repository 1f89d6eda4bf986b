"""The planner's map queries over stored missions: flow arrows of a tidal window, the hover
readout and failing cells of a policy, and fleet simulations from the map.

Rows become the core's inputs here (``mission_spec``/``window_spec`` → ``build_mission``, the
manifest's policies → decoded files); the numerics are :mod:`app.core.planner`. The current of
a window and decoded policy files are cached in-process (small LRUs keyed by their inputs
hash / SHA-256), so hovering and re-simulating do not rebuild them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import InvalidInput
from app.core.mission import Mission as CoreMission
from app.core.onboard import OnboardPolicy
from app.core.planner import (
    check_launch,
    failing_cells,
    fleet_config,
    fleet_geojson,
    flow_arrows,
    mission_margin,
    point_readout,
    simulate_mission,
    through_tide_start,
    through_tide_summary,
    tide_current,
)
from app.core.spec import build_mission
from app.db.models import FlowFile, Mission, Policy, TidalWindow
from app.services.errors import Busy, Conflict, NotFound
from app.services.manifest import manifest_policies
from app.services.missions import (
    choice_spec,
    get_mission,
    get_policy,
    get_window,
    mission_spec,
    window_spec,
)
from app.services.policyfiles import LRU, decoded_policy
from app.services.solves import built_from_current_inputs
from app.store import BlobStore

__all__ = [
    "Busy",
    "SimulationInputs",
    "policy_failing_cells",
    "policy_sample",
    "prepare_simulation",
    "prepare_simulation_and_close",
    "run_simulation",
    "window_flow",
]


_MISSIONS = LRU(4)  # a built core Mission holds a few fields of the grid's size
_SIMULATIONS = threading.BoundedSemaphore(2)  # two cores: at most two rollouts at once
SIMULATION_WAIT_S = 5.0
"""How long a third simulation waits for a slot before it is refused (429). Short: a waiting
request holds one of the process's database-session slots (``app.api.deps``)."""


@dataclass(frozen=True)
class _MissionInputs:
    """Everything :func:`build_mission` needs for one window, detached from the session."""

    mission: dict[str, Any]
    choices: list[dict[str, Any]]
    window: dict[str, Any]
    flow_files: dict[str, bytes]
    others: tuple[dict[str, Any], ...] = ()
    """The mission's other windows (through the tide: every window's current is built)."""

    @property
    def key(self) -> str:
        text = json.dumps(
            [self.mission, self.choices, self.window, list(self.others)],
            sort_keys=True,
            separators=(",", ":"),
        )
        return hashlib.sha256(text.encode()).hexdigest()


def _inputs(
    session: Session, mission: Mission, window: TidalWindow, store: BlobStore
) -> _MissionInputs:
    flow_file = session.get(FlowFile, window.flow_file_id) if window.flow_file_id else None
    files = {flow_file.sha256: store.get("flows", flow_file.sha256)} if flow_file else {}
    return _MissionInputs(
        mission=mission_spec(mission),
        choices=[choice_spec(c) for c in mission.path_choices],
        window=window_spec(window, flow_file),
        flow_files=files,
    )


def _built(inputs: _MissionInputs, max_cells: int) -> CoreMission:
    """The core mission with its path choices and this one window's current (cached)."""
    return _MISSIONS.get(
        (inputs.key, max_cells),
        lambda: build_mission(
            inputs.mission,
            inputs.choices,
            [inputs.window, *inputs.others],
            flow_files=inputs.flow_files,
            max_cells=max_cells,
        ),
    )


def window_flow(
    session: Session,
    store: BlobStore,
    mission_id: int,
    name: str,
    *,
    t: float,
    max_arrows: int,
    max_cells: int,
) -> dict[str, Any]:
    """Flow arrows of a stored window (synthetic or uploaded file) at ``t`` seconds into it.

    A window's current is steady, so ``t`` does not change the arrows; it is echoed so a
    client animating through a window needs no special case when currents vary in time."""
    mission = get_mission(session, mission_id)
    window = get_window(session, mission.id, name)
    inputs = _inputs(session, mission, window, store)
    built = _built(inputs, max_cells)
    out = flow_arrows(built, built.windows[0], max_arrows=max_arrows)
    return {**out, "window": window.name, "t": t, "steady": True}


def _policy_file(store: BlobStore, policy: Policy) -> OnboardPolicy:
    try:
        return decoded_policy(store, policy.sha256)
    except FileNotFoundError:
        raise NotFound(f"policy {policy.id}'s file is missing from the data directory") from None


def policy_sample(
    session: Session, store: BlobStore, policy_id: int, lon: float, lat: float
) -> dict[str, Any]:
    policy = get_policy(session, policy_id)
    return {"policy_id": policy.id, "lon": lon, "lat": lat} | point_readout(
        _policy_file(store, policy), lon, lat
    )


def policy_failing_cells(session: Session, store: BlobStore, policy_id: int) -> dict[str, Any]:
    """The feasibility summary and the failing cells of a stored policy."""
    policy = get_policy(session, policy_id)
    decoded = _policy_file(store, policy)
    try:
        contours = json.loads(store.get("contours", policy.sha256, ".geojson"))
    except FileNotFoundError:
        raise NotFound(
            f"policy {policy.id}'s contours file is missing from the data directory"
        ) from None
    cells, cut = failing_cells(decoded, contours)
    return {
        "policy_id": policy.id,
        "summary": policy.feasibility,
        "truncated": cut,
        "cells": cells,
    }


# -- simulations --------------------------------------------------------------------------


@dataclass(frozen=True)
class SimulationInputs:
    """A simulation request checked against the database, ready to run without it."""

    mission_id: int
    inputs: _MissionInputs
    files: dict[str, bytes]
    served: list[dict[str, Any]]
    launch: list[list[float]]
    counts: dict[str, int]
    seed: int
    duration_s: float
    disturbance: str
    controlled: bool
    compare_passive: bool
    max_cells: int
    wind_speed: float | None = None
    current_error: float = 0.0
    gps_sigma: float = 2.0
    control_period: float = 2.0
    actuator_response: float = 0.0
    margin: bool = False
    through_tide: bool = False


def prepare_simulation(
    session: Session,
    store: BlobStore,
    mission_id: int,
    request: Mapping[str, Any],
    *,
    max_drifters: int,
    max_duration_s: float,
    max_cells: int,
) -> SimulationInputs:
    """Check a simulation request and gather its inputs: the window's spec and the policy
    files the manifest serves for each path choice with drifters in that window.

    Raises InvalidInput (422) for an unknown window or path choice, too many drifters or too
    long a run; Conflict (409) naming every (window, path choice) without a policy yet.
    """
    mission = get_mission(session, mission_id)
    name = request["window"]
    window = session.scalar(
        select(TidalWindow).where(TidalWindow.mission_id == mission.id, TidalWindow.name == name)
    )
    if window is None:
        known = sorted(w.name for w in mission.windows)
        raise InvalidInput(
            f"window: mission {mission.name!r} has no tidal window {name!r}; known: {known}"
        )
    counts = dict(request["counts"])
    choices = {c.name: c for c in mission.path_choices}
    unknown = sorted(set(counts) - set(choices))
    if unknown:
        raise InvalidInput(
            f"counts: unknown path choice(s) {unknown} of mission {mission.name!r}; known: "
            f"{sorted(choices)}"
        )
    total = sum(counts.values())
    if total < 1:
        raise InvalidInput("counts: the fleet has no drifter; give at least one path choice n ≥ 1")
    if total > max_drifters:
        raise InvalidInput(
            f"counts: {total} drifters is more than the limit of {max_drifters} per simulation"
        )
    duration = float(request.get("duration_s") or min(7200.0, max_duration_s))
    if duration > max_duration_s:
        raise InvalidInput(
            f"duration_s: {duration:g} s is longer than the limit of {max_duration_s:g} s"
        )
    period = float(request.get("control_period_s", 2.0))
    if period > duration:
        raise InvalidInput(
            f"control_period_s: {period:g} s is longer than the simulated {duration:g} s"
        )
    through_tide = bool(request.get("through_tide", False))
    windows = [window]
    if through_tide:  # the start window first, then the others in the mission's order
        windows += [w for w in mission.windows if w.id != window.id]
        for w in windows:
            if w.flow.get("kind") != "synthetic":
                raise InvalidInput(
                    f"through_tide: window {w.name!r} takes its current from a flow file; "
                    "through the tide every window's current must be the synthetic one scaled "
                    "by the tidal discharge"
                )
    files, served, missing = {}, [], []
    for choice_name, n in counts.items():
        if n < 1:
            continue
        choice = choices[choice_name]
        in_manifest = manifest_policies(session, mission, choice)
        for w in windows:
            entry = in_manifest.get(w.name)
            if entry is None:
                missing.append(f"({w.name}, {choice_name})")
                continue
            _, policy = entry
            try:
                data = store.get("policies", policy.sha256)
            except FileNotFoundError:
                raise NotFound(
                    f"policy {policy.id}'s file is missing from the data directory"
                ) from None
            if through_tide:
                files.setdefault(choice_name, []).append(data)
            else:
                files[choice_name] = data
            current = built_from_current_inputs(session, policy, w, choice)
            served.append(
                {
                    "path_choice": choice_name,
                    "policy_id": policy.id,
                    "sha256": policy.sha256,
                    "current": current,
                }
                | ({"window": w.name} if through_tide else {})
            )
    if missing:
        raise Conflict(
            f"no policy yet for (window, path choice) {', '.join(missing)} of mission "
            f"{mission.name!r}: run a solve first"
        )
    if any(decoded_policy(store, p["sha256"]).meta.grid.epsg != mission.epsg for p in served):
        raise Conflict(
            f"a policy of window {window.name!r} was built in another UTM zone than mission "
            f"{mission.name!r} has now: solve it again"
        )
    inputs = _inputs(session, mission, window, store)
    if through_tide:
        inputs = dataclasses.replace(
            inputs, others=tuple(window_spec(w, None) for w in windows[1:])
        )
    return SimulationInputs(
        mission_id=mission.id,
        inputs=inputs,
        files=files,
        served=served,
        launch=[list(p) for p in request["launch"]],
        counts=counts,
        seed=int(request.get("seed") or 0),
        duration_s=duration,
        disturbance=request.get("disturbance", "constant"),
        controlled=bool(request.get("controlled", True)),
        compare_passive=bool(request.get("compare_passive", False)),
        max_cells=max_cells,
        wind_speed=request.get("wind_speed_m_s"),
        current_error=float(request.get("current_error", 0.0)),
        gps_sigma=float(request.get("gps_sigma_m", 2.0)),
        control_period=period,
        actuator_response=float(request.get("actuator_response_s", 0.0)),
        margin=bool(request.get("robustness_margin", False)),
        through_tide=through_tide,
    )


def prepare_simulation_and_close(*, session: Session, **options: Any) -> SimulationInputs:
    """:func:`prepare_simulation`, then the session closed: no connection is held while the
    fleet rolls out."""
    try:
        return prepare_simulation(session=session, **options)
    finally:
        session.close()


def run_simulation(prepared: SimulationInputs) -> dict[str, Any]:
    """Roll the fleet out (CPU only, no database): trajectories, outcomes, metrics, and the
    passive baseline's metrics when asked. At most two run at once in a process; a third
    waits up to :data:`SIMULATION_WAIT_S` and is then refused as :class:`Busy`."""
    if not _SIMULATIONS.acquire(timeout=SIMULATION_WAIT_S):
        raise Busy("two simulations are running already; try again in a minute")
    try:
        mission = _built(prepared.inputs, prepared.max_cells)
        window = mission.windows[0]
        line = check_launch(mission, prepared.launch)
        tide = None
        if prepared.through_tide:
            tide = tide_current(mission, through_tide_start(mission, window))
        config = fleet_config(
            mission, line, prepared.counts, seed=prepared.seed,
            duration_s=prepared.duration_s, disturbance=prepared.disturbance,
            wind_speed=prepared.wind_speed, current_error=prepared.current_error,
            gps_sigma=prepared.gps_sigma, control_period=prepared.control_period,
            actuator_response=prepared.actuator_response, through_tide=prepared.through_tide,
        )  # fmt: skip
        result = simulate_mission(
            mission, window, prepared.files, config, controlled=prepared.controlled, tide=tide
        )
        passive = None
        if prepared.compare_passive:
            passive = simulate_mission(
                mission, window, prepared.files, config, controlled=False, tide=tide
            ).metrics()
        margin = (
            mission_margin(mission, window, prepared.files, config, tide=tide)
            if prepared.margin
            else None
        )
    finally:
        _SIMULATIONS.release()
    metrics = result.metrics()
    return {
        "mission_id": prepared.mission_id,
        "window": window.name,
        "seed": prepared.seed,
        "duration_s": prepared.duration_s,
        "disturbance": prepared.disturbance,
        "controlled": prepared.controlled,
        "policies": prepared.served,
        **fleet_geojson(result, mission.grid),
        "metrics": metrics,
        "passive_metrics": passive,
        "wind_speed_m_s": config.b_max,
        "design_b_max_m_s": mission.b_max,
        "current_error": config.current_error,
        "gps_sigma_m": config.gps_sigma,
        "control_period_s": config.fix_interval,
        "actuator_response_s": config.actuator_response,
        "robustness_margin_m_s": None if margin is None else margin.margin_m_s,
        "robustness": None if margin is None else margin.to_dict(),
        "through_tide": None
        if tide is None
        else through_tide_summary(mission, window, tide, metrics["policy_switches"]),
    }
