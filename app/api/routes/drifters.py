"""The drifter registry and each drifter's manifest: the policy to use in each tidal window."""

from __future__ import annotations

from fastapi import APIRouter, Response, status

from app.api.deps import DB, Planner, PolicyUrlDep, Reader, Viewer
from app.api.schemas import (
    DeviceToken,
    DrifterCreated,
    DrifterIn,
    DrifterOut,
    DrifterPatch,
    Manifest,
    PathId,
)
from app.services import drifters
from app.services.errors import Forbidden

router = APIRouter(prefix="/drifters", tags=["drifters"])


@router.get("", response_model=list[DrifterOut])
def list_drifters(session: DB, _: Viewer) -> list[DrifterOut]:
    return [DrifterOut.model_validate(d) for d in drifters.list_drifters(session=session)]


@router.post("", response_model=DrifterCreated, status_code=status.HTTP_201_CREATED)
def register_drifter(body: DrifterIn, session: DB, _: Planner) -> DrifterCreated:
    """Register a drifter; the answer carries its device secret, shown only this once."""
    drifter, secret = drifters.register_drifter(
        session=session, name=body.name, mission_id=body.mission_id, path_choice=body.path_choice
    )
    return DrifterCreated(**DrifterOut.model_validate(drifter).model_dump(), token=secret)


@router.post("/{drifter_id}/token", response_model=DeviceToken)
def rotate_drifter_token(drifter_id: PathId, session: DB, _: Planner) -> DeviceToken:
    """Issue a new device secret; the previous one stops working at once."""
    return DeviceToken(token=drifters.rotate_drifter_token(session=session, drifter_id=drifter_id))


@router.get("/{drifter_id}", response_model=DrifterOut)
def get_drifter(drifter_id: PathId, session: DB, _: Viewer) -> DrifterOut:
    return DrifterOut.model_validate(drifters.drifter_by_id(session=session, drifter_id=drifter_id))


@router.patch("/{drifter_id}", response_model=DrifterOut)
def assign_drifter(drifter_id: PathId, body: DrifterPatch, session: DB, _: Planner) -> DrifterOut:
    """Move a drifter to another mission and/or path choice."""
    drifter = drifters.assign_drifter(
        session=session, drifter_id=drifter_id, mission_id=body.mission_id,
        path_choice=body.path_choice,
    )  # fmt: skip
    return DrifterOut.model_validate(drifter)


@router.delete("/{drifter_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_drifter(drifter_id: PathId, session: DB, _: Planner) -> Response:
    drifters.delete_drifter(session=session, drifter_id=drifter_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{drifter_id}/manifest", response_model=Manifest)
def get_drifter_manifest(
    drifter_id: PathId, session: DB, policy_url: PolicyUrlDep, who: Reader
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
    return Manifest.model_validate(
        drifters.drifter_manifest(session=session, drifter_id=drifter_id, policy_url=policy_url)
    )
