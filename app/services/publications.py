"""Publications as the API answers them: what publishing now would freeze, publishing, and
the record of past publications (the rules are in ``app.services.manifest``)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import PathChoice, Policy, Publication, TidalWindow
from app.services.manifest import CheckedEntry, check_publication, publish
from app.services.missions import get_mission

__all__ = ["list_publications", "publication_check", "publication_record", "publish_mission"]


def publication_record(session: Session, publication: Publication) -> dict[str, Any]:
    """A publication's entries (by window and path choice name) and its override, if any."""
    entries = []
    for entry in publication.entries:
        policy = session.get(Policy, entry.policy_id)
        entries.append(
            {
                "window": session.get(TidalWindow, entry.window_id).name,
                "path_choice": session.get(PathChoice, entry.path_choice_id).name,
                "policy_id": policy.id,
                "sha256": policy.sha256,
                "current": entry.current,
            }
        )
    override = None
    if publication.override_reason is not None:
        override = {
            "reason": publication.override_reason,
            "by": publication.created_by,
            "at": publication.created_at,
            "problems": publication.override_problems,
        }
    return {
        "id": publication.id,
        "mission_id": publication.mission_id,
        "created_at": publication.created_at,
        "created_by": publication.created_by,
        "entries": entries,
        "override": override,
    }


def _checked_entry(entry: CheckedEntry) -> dict[str, Any]:
    policy, state = entry.policy, entry.state
    return {
        "window": entry.window,
        "path_choice": entry.path_choice,
        "current_inputs": entry.current_inputs,
        "policy_id": None if policy is None else policy.id,
        "sha256": None if policy is None else policy.sha256,
        "current": None if state is None else state.current,
        "certified": None if state is None else state.certified,
        "feasible": None if state is None else state.feasible,
    }


def publication_check(*, session: Session, mission_id: int) -> dict[str, Any]:
    """What publishing now would freeze (``check_publication``); changes nothing."""
    check = check_publication(session, get_mission(session, mission_id))
    return {
        "mission_id": mission_id,
        "ready": check.refusal is None,
        "blocked": check.blocked,
        "refusal": check.refusal,
        "entries": [_checked_entry(e) for e in check.entries],
        "uncovered": [{"kind": k, "start": start, "end": end} for k, start, end in check.uncovered],
        "problems": [asdict(p) for p in check.problems],
    }


def publish_mission(
    *, session: Session, mission_id: int, created_by: str, override_reason: str | None
) -> dict[str, Any]:
    """``publish``, committed; the publication's record."""
    mission = get_mission(session, mission_id)
    publication = publish(session, mission, created_by, override_reason=override_reason)
    session.commit()
    return publication_record(session, publication)


def list_publications(*, session: Session, mission_id: int) -> list[dict[str, Any]]:
    """The mission's publications, newest first."""
    get_mission(session, mission_id)
    rows = session.scalars(
        select(Publication)
        .where(Publication.mission_id == mission_id)
        .order_by(Publication.id.desc())
    )
    return [publication_record(session, p) for p in rows]
