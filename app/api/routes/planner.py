"""The planner's map: flow arrows of a tidal window, a policy's hover readout and failing
cells, fleet simulations run from the map (app/services/planner.py), and publishing the
policy set drifters download (app/services/manifest.py)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool

from app.api.deps import DB, Planner, SettingsDep, StoreDep, Viewer
from app.api.schemas import (
    FeasibilityOut,
    FlowArrows,
    PathId,
    PolicySample,
    PublicationCheckOut,
    PublicationOut,
    PublishIn,
    SimulationIn,
    SimulationOut,
)
from app.core.errors import InvalidInput
from app.services import planner, publications

router = APIRouter(tags=["planner"])


@router.get("/missions/{mission_id}/windows/{name}/flow", response_model=FlowArrows)
def get_window_flow(
    mission_id: PathId,
    name: str,
    session: DB,
    settings: SettingsDep,
    store: StoreDep,
    _: Viewer,
    t: Annotated[
        float, Query(ge=0, le=86_400, allow_inf_nan=False, description="Seconds into the window.")
    ] = 0.0,
    max_arrows: Annotated[
        int, Query(ge=1, le=100_000, description="At most this many arrows (see /config).")
    ] = 400,
) -> dict[str, Any]:
    """The window's current as GeoJSON Points (lon/lat) with ``u``/``v`` (true east/north,
    m/s), ``speed`` and ``bearing_deg``, on a regular subgrid of the water cells."""
    if max_arrows > settings.flow_max_arrows:
        raise InvalidInput(
            f"max_arrows: {max_arrows} is more than the limit of {settings.flow_max_arrows}"
        )
    return planner.window_flow(
        session=session, store=store, mission_id=mission_id, name=name,
        t=t, max_arrows=max_arrows, max_cells=settings.max_cells,
    )  # fmt: skip


@router.get("/policies/{policy_id}/sample", response_model=PolicySample)
def sample_policy(
    policy_id: PathId,
    session: DB,
    store: StoreDep,
    _: Viewer,
    lon: Annotated[float, Query(ge=-180, le=180, allow_inf_nan=False, description="Degrees.")],
    lat: Annotated[float, Query(ge=-90, le=90, allow_inf_nan=False, description="Degrees.")],
) -> dict[str, Any]:
    """V_shore, V_center and heading of the cell under a point, and whether the on-board
    controller would be in danger or in the target there. Outside the grid: ``inside_grid``
    false."""
    return planner.policy_sample(
        session=session, store=store, policy_id=policy_id, lon=lon, lat=lat
    )


@router.get("/policies/{policy_id}/feasibility", response_model=FeasibilityOut)
def get_policy_feasibility(
    policy_id: PathId, session: DB, store: StoreDep, _: Viewer
) -> dict[str, Any]:
    """The feasibility report and its failing cells as GeoJSON Points (lon/lat), each with
    its times and deficit."""
    return planner.policy_failing_cells(session=session, store=store, policy_id=policy_id)


@router.post("/missions/{mission_id}/simulations", response_model=SimulationOut)
async def run_fleet_simulation(
    mission_id: PathId,
    body: SimulationIn,
    session: DB,
    settings: SettingsDep,
    store: StoreDep,
    _: Planner,
) -> dict[str, Any]:
    """Roll a fleet out from a launch line with the policies the manifest serves for the
    window, and return per drifter its track (segments by mode) and outcome, with the
    metrics (and the passive baseline's when ``compare_passive``). Synchronous; bounded by
    ``max_sim_drifters`` and ``max_sim_duration_s`` (see /config).

    Stress options, each seeded by ``seed``: ``wind_speed_m_s`` (the disturbance's magnitude,
    default the mission's b̄), ``current_error`` (the simulated current is (1 ± F)·w plus a
    divergence-free perturbation of relative RMS F that does not cross the banks),
    ``gps_sigma_m``, ``control_period_s``, ``actuator_response_s``. With
    ``robustness_margin`` the answer also gives the largest worst-case wind speed at which no
    drifter beaches with these settings (a bisection to 0.005 m/s: about 8 more rollouts, so
    several times the time of the simulation itself)."""
    prepared = await run_in_threadpool(
        lambda: planner.prepare_simulation_and_close(
            session=session, store=store, mission_id=mission_id, request=body.model_dump(),
            max_drifters=settings.sim_max_drifters, max_duration_s=settings.sim_max_duration_s,
            max_cells=settings.max_cells,
        )
    )  # fmt: skip
    return await run_in_threadpool(planner.run_simulation, prepared)


# -- publications ---------------------------------------------------------------------------


@router.get(
    "/missions/{mission_id}/publication-check", response_model=PublicationCheckOut,
    tags=["publications"],
)  # fmt: skip
def get_publication_check(mission_id: PathId, session: DB, _: Viewer) -> PublicationCheckOut:
    """What publishing now would freeze per (window, path choice), with each policy's state
    (current, certified, feasible), the parts of the cycle no window covers, and every
    problem a publish without an override is refused for (``refusal``: its 409 sentence).
    Changes nothing."""
    return PublicationCheckOut.model_validate(
        publications.publication_check(session=session, mission_id=mission_id)
    )


@router.post(
    "/missions/{mission_id}/publish", response_model=PublicationOut, status_code=201,
    tags=["publications"],
)  # fmt: skip
def publish_mission(
    mission_id: PathId, session: DB, token: Planner, body: PublishIn | None = None
) -> PublicationOut:
    """Freeze the policy set drifters download: per (window, path choice), the newest policy
    built from the current inputs. From now on every drifter manifest of the mission serves
    this publication until the next one.

    409 naming every (window, path choice) without a policy yet; 409 naming every outdated,
    uncertified or failing policy and every part of the cycle no window covers (see
    ``GET …/publication-check``), unless the body gives an ``override`` with a reason: then
    the set is published and the override (who, when, why, what it overrode) is recorded on
    the publication and marked in the manifests. No body: publish only what nothing refuses."""
    reason = body.override.reason if body and body.override else None
    return PublicationOut.model_validate(
        publications.publish_mission(
            session=session, mission_id=mission_id, created_by=token.name, override_reason=reason
        )
    )


@router.get(
    "/missions/{mission_id}/publications", response_model=list[PublicationOut],
    tags=["publications"],
)  # fmt: skip
def list_publications(mission_id: PathId, session: DB, _: Viewer) -> list[PublicationOut]:
    """The mission's publications, newest first; the first is what manifests serve."""
    rows = publications.list_publications(session=session, mission_id=mission_id)
    return [PublicationOut.model_validate(p) for p in rows]
