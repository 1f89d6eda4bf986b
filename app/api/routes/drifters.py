"""The drifter registry and each drifter's manifest: the policy to use in each tidal window."""

from __future__ import annotations

from dataclasses import asdict

from fastapi import APIRouter, Request, Response, status
from sqlalchemy import select

from app.api.deps import DB, Planner, Reader, Viewer
from app.api.routes.policies import policy_url
from app.api.schemas import (
    DeviceToken,
    DrifterCreated,
    DrifterIn,
    DrifterOut,
    DrifterPatch,
    Manifest,
    ManifestEntry,
    PathId,
)
from app.core.flow.tide import T_M2, parse_epoch
from app.db.models import Drifter, Mission, PathChoice
from app.services.errors import Conflict, Forbidden, NotFound
from app.services.manifest import latest_publication, manifest_policies, policy_state
from app.services.missions import get_mission
from app.services.tokens import issue_device_token

router = APIRouter(prefix="/drifters", tags=["drifters"])


def _drifter(session, drifter_id: int) -> Drifter:
    drifter = session.get(Drifter, drifter_id)
    if drifter is None:
        raise NotFound(f"no drifter with id {drifter_id}")
    return drifter


def _choice_id(session, mission: Mission, name: str) -> int:
    choice = session.scalar(
        select(PathChoice).where(PathChoice.mission_id == mission.id, PathChoice.name == name)
    )
    if choice is None:
        known = [c.name for c in mission.path_choices]
        raise NotFound(f"mission {mission.name!r} has no path choice {name!r}; known: {known}")
    return choice.id


def drifter_out(session, drifter: Drifter) -> DrifterOut:
    return DrifterOut(
        id=drifter.id,
        name=drifter.name,
        mission_id=drifter.mission_id,
        path_choice=session.get(PathChoice, drifter.path_choice_id).name,
        created_at=drifter.created_at,
    )


@router.get("", response_model=list[DrifterOut])
def list_drifters(session: DB, _: Viewer) -> list[DrifterOut]:
    drifters = session.scalars(select(Drifter).order_by(Drifter.id))
    return [drifter_out(session, d) for d in drifters]


@router.post("", response_model=DrifterCreated, status_code=status.HTTP_201_CREATED)
def register_drifter(body: DrifterIn, session: DB, _: Planner) -> DrifterCreated:
    """Register a drifter; the answer carries its device secret, shown only this once."""
    if session.scalar(select(Drifter.id).where(Drifter.name == body.name)) is not None:
        raise Conflict(f"a drifter named {body.name!r} is registered already")
    mission = get_mission(session, body.mission_id)
    drifter = Drifter(
        name=body.name,
        mission_id=mission.id,
        path_choice_id=_choice_id(session, mission, body.path_choice),
    )
    secret = issue_device_token(drifter)
    session.add(drifter)
    session.commit()
    return DrifterCreated(**drifter_out(session, drifter).model_dump(), token=secret)


@router.post("/{drifter_id}/token", response_model=DeviceToken)
def rotate_drifter_token(drifter_id: PathId, session: DB, _: Planner) -> DeviceToken:
    """Issue a new device secret; the previous one stops working at once."""
    drifter = _drifter(session, drifter_id)
    secret = issue_device_token(drifter)
    session.commit()
    return DeviceToken(token=secret)


@router.get("/{drifter_id}", response_model=DrifterOut)
def get_drifter(drifter_id: PathId, session: DB, _: Viewer) -> DrifterOut:
    return drifter_out(session, _drifter(session, drifter_id))


@router.patch("/{drifter_id}", response_model=DrifterOut)
def assign_drifter(drifter_id: PathId, body: DrifterPatch, session: DB, _: Planner) -> DrifterOut:
    """Move a drifter to another mission and/or path choice."""
    drifter = _drifter(session, drifter_id)
    mission_id = drifter.mission_id if body.mission_id is None else body.mission_id
    mission = get_mission(session, mission_id)
    if body.path_choice is None and mission.id != drifter.mission_id:
        raise Conflict("moving a drifter to another mission needs its path choice there too")
    name = body.path_choice or session.get(PathChoice, drifter.path_choice_id).name
    drifter.mission_id, drifter.path_choice_id = mission.id, _choice_id(session, mission, name)
    session.commit()
    return drifter_out(session, drifter)


@router.delete("/{drifter_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_drifter(drifter_id: PathId, session: DB, _: Planner) -> Response:
    session.delete(_drifter(session, drifter_id))
    session.commit()
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{drifter_id}/manifest", response_model=Manifest)
def get_drifter_manifest(
    request: Request, drifter_id: PathId, session: DB, who: Reader
) -> Manifest:
    """For each tidal window of the drifter's mission, the policy for its path choice (URL,
    SHA-256, size), so the drifter can sync once and cycle policies through the day.

    Once the mission has been published, that is the latest publication's policy. Before,
    it is the newest policy built from the current inputs; a solve of older inputs that
    finished later does not displace it, and until a window is re-solved after an edit its
    newest older policy is listed. Each entry says whether its policy is built from the
    mission's current inputs, certified and feasible, and whether the publication serving it
    was made under an override."""
    if not who.may_read_drifter(drifter_id):
        raise Forbidden("a drifter may read only its own manifest")
    drifter = _drifter(session, drifter_id)
    mission = get_mission(session, drifter.mission_id)
    choice = session.get(PathChoice, drifter.path_choice_id)
    served = manifest_policies(session, mission, choice)
    publication = latest_publication(session, mission)
    overridden = publication is not None and publication.override_reason is not None
    entries = [
        ManifestEntry(
            window=window.name,
            validity={"kind": window.validity_kind, "start": window.start, "end": window.end},
            policy_id=policy.id,
            sha256=policy.sha256,
            size=policy.size,
            url=policy_url(request, policy),
            created_at=policy.created_at,
            **asdict(policy_state(session, policy, window, choice)),
            overridden=overridden,
        )
        for window, policy in served.values()
    ]
    missing = [w.name for w in mission.windows if w.name not in served]
    return Manifest(
        drifter=drifter.name,
        mission=mission.name,
        path_choice=choice.name,
        tidal_reference={
            "epoch": mission.tidal_epoch,
            "epoch_unix_s": parse_epoch(mission.tidal_epoch),
            "period_s": T_M2,
        },
        policies=entries,
        missing=missing,
        publication_id=publication.id if publication is not None else None,
    )
