"""The drifter registry: register, assign, rotate a device secret, and each drifter's
manifest (the policy to use in each tidal window)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.flow.tide import T_M2, parse_epoch
from app.db.models import Drifter, Mission, PathChoice
from app.services.errors import Conflict, NotFound
from app.services.manifest import latest_publication, manifest_policies, policy_state
from app.services.missions import get_mission
from app.services.policies import PolicyUrl
from app.services.tokens import issue_device_token

__all__ = [
    "assign_drifter",
    "delete_drifter",
    "drifter_by_id",
    "drifter_manifest",
    "drifter_record",
    "get_drifter",
    "list_drifters",
    "register_drifter",
    "rotate_drifter_token",
]


def get_drifter(session: Session, drifter_id: int) -> Drifter:
    drifter = session.get(Drifter, drifter_id)
    if drifter is None:
        raise NotFound(f"no drifter with id {drifter_id}")
    return drifter


def _choice_id(session: Session, mission: Mission, name: str) -> int:
    choice = session.scalar(
        select(PathChoice).where(PathChoice.mission_id == mission.id, PathChoice.name == name)
    )
    if choice is None:
        known = [c.name for c in mission.path_choices]
        raise NotFound(f"mission {mission.name!r} has no path choice {name!r}; known: {known}")
    return choice.id


def drifter_record(session: Session, drifter: Drifter) -> dict[str, Any]:
    """A drifter as the API answers it (its path choice by name)."""
    return {
        "id": drifter.id,
        "name": drifter.name,
        "mission_id": drifter.mission_id,
        "path_choice": session.get(PathChoice, drifter.path_choice_id).name,
        "created_at": drifter.created_at,
    }


def list_drifters(*, session: Session) -> list[dict[str, Any]]:
    drifters = session.scalars(select(Drifter).order_by(Drifter.id))
    return [drifter_record(session, d) for d in drifters]


def register_drifter(
    *, session: Session, name: str, mission_id: int, path_choice: str
) -> tuple[dict[str, Any], str]:
    """A new drifter's record and its device secret (shown only this once)."""
    if session.scalar(select(Drifter.id).where(Drifter.name == name)) is not None:
        raise Conflict(f"a drifter named {name!r} is registered already")
    mission = get_mission(session, mission_id)
    drifter = Drifter(
        name=name, mission_id=mission.id, path_choice_id=_choice_id(session, mission, path_choice)
    )
    secret = issue_device_token(drifter)
    session.add(drifter)
    session.commit()
    return drifter_record(session, drifter), secret


def rotate_drifter_token(*, session: Session, drifter_id: int) -> str:
    """A new device secret; the previous one stops working at once."""
    secret = issue_device_token(get_drifter(session, drifter_id))
    session.commit()
    return secret


def drifter_by_id(*, session: Session, drifter_id: int) -> dict[str, Any]:
    return drifter_record(session, get_drifter(session, drifter_id))


def assign_drifter(
    *, session: Session, drifter_id: int, mission_id: int | None, path_choice: str | None
) -> dict[str, Any]:
    """Move a drifter to another mission and/or path choice (None: keep it)."""
    drifter = get_drifter(session, drifter_id)
    mission = get_mission(session, drifter.mission_id if mission_id is None else mission_id)
    if path_choice is None and mission.id != drifter.mission_id:
        raise Conflict("moving a drifter to another mission needs its path choice there too")
    name = path_choice or session.get(PathChoice, drifter.path_choice_id).name
    drifter.mission_id, drifter.path_choice_id = mission.id, _choice_id(session, mission, name)
    session.commit()
    return drifter_record(session, drifter)


def delete_drifter(*, session: Session, drifter_id: int) -> None:
    session.delete(get_drifter(session, drifter_id))
    session.commit()


def drifter_manifest(*, session: Session, drifter_id: int, policy_url: PolicyUrl) -> dict[str, Any]:
    """The fields of a drifter's manifest (``app.api.schemas.Manifest``)."""
    drifter = get_drifter(session, drifter_id)
    mission = get_mission(session, drifter.mission_id)
    choice = session.get(PathChoice, drifter.path_choice_id)
    served = manifest_policies(session, mission, choice)
    publication = latest_publication(session, mission)
    overridden = publication is not None and publication.override_reason is not None
    entries = [
        {
            "window": window.name,
            "validity": {"kind": window.validity_kind, "start": window.start, "end": window.end},
            "policy_id": policy.id,
            "sha256": policy.sha256,
            "size": policy.size,
            "url": policy_url(policy.id),
            "created_at": policy.created_at,
            **asdict(policy_state(session, policy, window, choice)),
            "overridden": overridden,
        }
        for window, policy in served.values()
    ]
    missing = [w.name for w in mission.windows if w.name not in served]
    return {
        "drifter": drifter.name,
        "mission": mission.name,
        "path_choice": choice.name,
        "tidal_reference": {
            "epoch": mission.tidal_epoch,
            "epoch_unix_s": parse_epoch(mission.tidal_epoch),
            "period_s": T_M2,
        },
        "policies": entries,
        "missing": missing,
        "publication_id": publication.id if publication is not None else None,
    }
