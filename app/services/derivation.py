"""Fleet events derived from the stored fixes, and the regions the fleet is judged by.

Events are a pure function of a drifter's stored fixes (:mod:`app.core.track`), so late or
repeated batches give the same answer as timely ones. A derivation resumes from where the last
one stopped (a replay checkpoint) and replays the whole track only when a fix arrived before it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import shapely
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.core.flow.tide import parse_epoch
from app.core.geometry import parse_regions
from app.core.mission import own_labels
from app.core.onboard import OnboardPolicy
from app.core.track import Event, EventReplay, ReplayCheckpoint, replay_events
from app.db.models import Drifter, FleetEvent, Mission, PathChoice
from app.services.manifest import manifest_policies
from app.services.policyfiles import decoded_policy
from app.services.tracks import dialect_insert, drifter_fixes, fixes_from
from app.store import BlobStore

__all__ = [
    "Derived",
    "PolicyContext",
    "branch_regions",
    "derive_events",
    "detail_json",
    "inputs_digest",
    "policy_context",
]


def _union(regions: dict[str, Any], labels: Iterable[str]):
    pieces = [regions[label] for label in labels if label in regions]
    return shapely.union_all(pieces) if pieces else None


def branch_regions(mission: Mission) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(branch, wrong)`` per path-choice name, lon/lat polygons (or None).

    A choice's *branch* is its centre regions that are not a centre of every choice (the lane
    down its own branch); its *wrong* area is its shore regions that are not shore for every
    choice (the barriers and lanes of the branch not taken).
    """
    collection = {
        "type": "FeatureCollection",
        "features": [
            {"type": "Feature", "properties": r.properties, "geometry": r.geometry}
            for r in mission.regions
        ],
    }
    regions = parse_regions(collection) if mission.regions else {}
    choices = mission.path_choices
    branch = {
        name: _union(regions, labels) for name, labels in own_labels(choices, "center").items()
    }
    wrong = {name: _union(regions, labels) for name, labels in own_labels(choices, "shore").items()}
    return branch, wrong


@dataclass(frozen=True)
class PolicyContext:
    """What a path choice's drifters are judged by: the policies the manifest serves (by
    window), decoded, and the area of the branch not taken. The same for every drifter of the
    choice, so a derivation run builds it once per (mission, path choice). ``digest`` names
    these inputs: a replay checkpoint is only valid for the digest it was made under."""

    served_sha: dict[str, str]
    policies: list[OnboardPolicy]
    wrong_branch: Any
    digest: bytes
    tidal_epoch: float = 0.0
    """The mission's tidal reference (UNIX s of phase 0°), for ``tidal_phase`` policies."""


def policy_context(
    session: Session, mission: Mission, choice: PathChoice, store: BlobStore
) -> PolicyContext:
    served = manifest_policies(session, mission, choice)
    _, wrong = branch_regions(mission)
    served_sha = {name: p.sha256 for name, (_, p) in served.items()}
    wrong_branch = wrong.get(choice.name)
    tidal_epoch = parse_epoch(mission.tidal_epoch)
    return PolicyContext(
        served_sha=served_sha,
        policies=[decoded_policy(store, p.sha256) for _, p in served.values()],
        wrong_branch=wrong_branch,
        digest=inputs_digest(
            {**served_sha, "tidal_epoch": repr(tidal_epoch)}, {"wrong": wrong_branch}
        ),
        tidal_epoch=tidal_epoch,
    )


def inputs_digest(names: dict[str, str], areas: dict[str, Any]) -> bytes:
    """SHA-256 of named strings and named areas (None or a geometry), in name order."""
    parts = [f"{k}={v}".encode() for k, v in sorted(names.items())]
    parts += [
        k.encode() + b"=" + (b"" if area is None else shapely.to_wkb(area))
        for k, area in sorted(areas.items())
    ]
    return hashlib.sha256(b"|".join(parts)).digest()


@dataclass(frozen=True)
class Derived:
    """What :func:`derive_events` did: the events it added (with their row ids), and where
    the next derivation of the drifter can resume (None: from the start)."""

    added: list[tuple[int, Event]]
    checkpoint: ReplayCheckpoint | None


def derive_events(
    session: Session,
    drifter: Drifter,
    store: BlobStore,
    *,
    now: datetime,
    stale_after_s: float,
    context: PolicyContext | None = None,
    since: ReplayCheckpoint | None = None,
) -> Derived:
    """Recompute the drifter's events from its fixes and bring the stored set in line: new
    events are added, events no longer raised are removed, acknowledgements are kept.

    ``since`` (a checkpoint of an earlier derivation under the same ``context.digest``)
    resumes the replay there: only the fixes from it on are read and replayed, and only the
    stored events at their times compared, with the result a replay of the whole track gives;
    a fix that arrived late before it voids it (the whole track is then replayed).
    ``context`` is the drifter's path choice's, built when omitted.
    """
    if context is None:
        mission = session.get(Mission, drifter.mission_id)
        choice = session.get(PathChoice, drifter.path_choice_id)
        context = policy_context(session, mission, choice, store)
    fixes = None if since is None else fixes_from(session, drifter.id, since.key, since.count)
    if fixes is None:
        since = None
        fixes = drifter_fixes(session, drifter.id)
    replay = EventReplay([], None)
    if fixes and context.policies:
        replay = replay_events(
            fixes,
            policies=context.policies,
            wrong_branch=context.wrong_branch,
            served_sha=context.served_sha,
            now=now,
            stale_after_s=stale_after_s,
            since=since,
            tidal_epoch=context.tidal_epoch,
        )
    wanted = {(e.kind, e.t): e for e in replay.events}
    compared = select(FleetEvent).where(FleetEvent.drifter_id == drifter.id)
    if since is not None:
        compared = compared.where(FleetEvent.t >= since.key[0])
    stored = {(row.kind, row.t): row for row in session.scalars(compared)}
    gone = [row.id for key, row in stored.items() if key not in wanted]
    if gone:
        session.execute(delete(FleetEvent).where(FleetEvent.id.in_(gone)))
    new = [event for key, event in wanted.items() if key not in stored]
    if not new:
        return Derived([], replay.checkpoint)
    # ON CONFLICT DO NOTHING: another process deriving the same drifter at the same time
    # inserts the same events; each is added (and published) once.
    table = FleetEvent.__table__
    statement = (
        dialect_insert(session)(table)
        .on_conflict_do_nothing(index_elements=["drifter_id", "kind", "t"])
        .returning(table.c.id, table.c.kind, table.c.t)
    )
    rows = [
        {"drifter_id": drifter.id, "kind": e.kind, "t": e.t, "detail": detail_json(e.detail),
         "created_at": now, "acknowledged_at": None, "acknowledged_by": None}
        for e in new
    ]  # fmt: skip
    inserted = {(kind, t): id_ for id_, kind, t in session.execute(statement, rows)}
    added = [(inserted[e.kind, e.t], e) for e in new if (e.kind, e.t) in inserted]
    return Derived(added, replay.checkpoint)


def detail_json(detail: dict[str, Any]) -> dict[str, Any]:
    """An event's detail as JSON values (no NaN, times as ISO 8601)."""
    out = {}
    for key, value in detail.items():
        if isinstance(value, float) and value != value:  # NaN
            value = None
        elif isinstance(value, datetime):
            value = value.isoformat()
        out[key] = value
    return out
