"""Which policy a drifter uses in each tidal window: the manifest's one rule, and publishing.

Before a mission is published, a drifter gets, per window, the newest policy built from the
mission's current inputs (:func:`newest_policies`). Once a planner has published
(:func:`publish`), it gets what the mission's latest publication froze, whatever has been
solved since, so a re-solve while drifters are out does not silently change what they
download; a window or path choice added after that publication waits for the next one.
Everything that asks which policy a drifter runs (its manifest, the event deriver's policy
check, the planner's simulations) goes through :func:`manifest_policies`.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.reach import METHODS
from app.db.models import (
    Mission,
    PathChoice,
    Policy,
    Publication,
    PublicationEntry,
    TidalWindow,
    utcnow,
)
from app.services.errors import Conflict
from app.services.solves import built_from_current_inputs, current_inputs_hash

__all__ = ["latest_publication", "manifest_policies", "newest_policies", "publish"]


def newest_policies(
    session: Session, mission: Mission, choice: PathChoice
) -> dict[str, tuple[TidalWindow, Policy]]:
    """Window name → (window, policy) for every window that has a policy for ``choice``.

    The policy is the newest built from the current inputs, so a solve of older inputs that
    finished later does not displace it; until a window is re-solved after an edit, its
    newest older policy stands in.
    """
    out = {}
    for window in mission.windows:
        current = [current_inputs_hash(session, window, choice, m) for m in METHODS]
        newest = (
            select(Policy)
            .where(Policy.window_id == window.id, Policy.path_choice_id == choice.id)
            .order_by(Policy.id.desc())
            .limit(1)
        )
        policy = session.scalar(newest.where(Policy.inputs_hash.in_(current)))
        policy = policy or session.scalar(newest)
        if policy is not None:
            out[window.name] = (window, policy)
    return out


def latest_publication(session: Session, mission: Mission) -> Publication | None:
    return session.scalar(
        select(Publication)
        .where(Publication.mission_id == mission.id)
        .order_by(Publication.id.desc())
        .limit(1)
    )


def manifest_policies(
    session: Session, mission: Mission, choice: PathChoice
) -> dict[str, tuple[TidalWindow, Policy]]:
    """Window name → (window, policy) a drifter on ``choice`` is served: the latest
    publication's entries once the mission has one, else :func:`newest_policies`. Windows are
    in the mission's order; a window without a policy is absent."""
    publication = latest_publication(session, mission)
    if publication is None:
        return newest_policies(session, mission, choice)
    frozen = {
        e.window_id: e.policy_id for e in publication.entries if e.path_choice_id == choice.id
    }
    return {
        w.name: (w, session.get(Policy, frozen[w.id])) for w in mission.windows if w.id in frozen
    }


def publish(session: Session, mission: Mission, created_by: str) -> Publication:
    """Freeze, per (window, path choice), the policy :func:`newest_policies` gives now.

    Raises Conflict when the mission has no window or path choice, or naming every
    (window, path choice) that has no policy yet. The caller commits.
    """
    if not mission.windows or not mission.path_choices:
        raise Conflict(
            f"mission {mission.name!r} has no tidal window or no path choice: nothing to publish"
        )
    entries, missing = [], []
    for choice in mission.path_choices:
        served = newest_policies(session, mission, choice)
        for window in mission.windows:
            if window.name not in served:
                missing.append(f"({window.name}, {choice.name})")
                continue
            policy = served[window.name][1]
            current = built_from_current_inputs(session, policy, window, choice)
            entries.append(
                PublicationEntry(
                    window_id=window.id, path_choice_id=choice.id, policy_id=policy.id,
                    current=current,
                )
            )  # fmt: skip
    if missing:
        raise Conflict(
            f"no policy yet for (window, path choice) {', '.join(missing)} of mission "
            f"{mission.name!r}: run a solve and publish when it has finished"
        )
    publication = Publication(
        mission_id=mission.id, created_at=utcnow(), created_by=created_by, entries=entries
    )
    session.add(publication)
    session.flush()
    return publication
