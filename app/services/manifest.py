"""Which policy a drifter uses in each tidal window: the manifest's one rule."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.reach import METHODS
from app.db.models import Mission, PathChoice, Policy, TidalWindow
from app.services.solves import current_inputs_hash

__all__ = ["manifest_policies"]


def manifest_policies(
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
