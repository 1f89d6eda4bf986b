"""Telemetry use cases: store decoded fixes exactly once, derive events, summarise the fleet.

Storage is idempotent: a fix is keyed by ``(drifter, t, seq_key)`` and inserted with
``ON CONFLICT DO NOTHING``, so a batch resent after a GSM drop changes nothing and reports its
fixes as duplicates. The request's transaction commits before anything is acknowledged, so an
acknowledged fix is never lost and a failed request stores nothing.

Derived data (segments, velocities, events) are pure functions of a drifter's stored fixes
(:mod:`app.core.track`), recomputed from all of them, so late or repeated batches give the same
answer as timely ones.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from functools import partial
from typing import Any

import shapely
from sqlalchemy import Select, delete, func, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from app.core.fixes import Fix, Rejected
from app.core.geometry import parse_regions
from app.core.mission import own_labels
from app.core.onboard import OnboardPolicy
from app.core.track import Event, actuated_fraction, detect_events
from app.db.models import Drifter, FleetEvent, Mission, PathChoice, TelemetryFix
from app.services.errors import NotFound
from app.services.manifest import manifest_policies
from app.services.policyfiles import LRU, decoded_policy
from app.store import BlobStore

__all__ = [
    "INSERT_CHUNK",
    "TRACK_CACHE_SIZE",
    "IngestResult",
    "PolicyContext",
    "branch_regions",
    "derive_events",
    "detail_json",
    "drifter_fixes",
    "fix_json",
    "fleet_summary",
    "policy_context",
    "store_fixes",
]

INSERT_CHUNK = 500
"""Rows per executed INSERT batch: bounds each statement's bound parameters (SQLite's limit)."""

NO_SEQ = -1


@dataclass(frozen=True)
class IngestResult:
    """Per input item ``accepted | duplicate | rejected`` (with the reason), and the counts."""

    results: list[dict[str, Any]]
    accepted: list[Fix]

    def counts(self) -> dict[str, int]:
        out = {"accepted": 0, "duplicate": 0, "rejected": 0}
        for r in self.results:
            out[r["status"]] += 1
        return out


def _row(drifter_id: int, fix: Fix, protocol: str, now: datetime) -> dict[str, Any]:
    return {
        "drifter_id": drifter_id,
        "t": fix.t,
        "seq_key": NO_SEQ if fix.seq is None else fix.seq,
        "lat": fix.lat,
        "lon": fix.lon,
        "mode": fix.mode,
        "policy_sha": fix.policy_sha,
        "battery_v": fix.battery_v,
        "hdop": fix.hdop,
        "sats": fix.sats,
        "protocol": protocol,
        "received_at": now,
    }


def _insert(session: Session):
    """The dialect's ``insert`` construct, which has ``on_conflict_do_nothing``."""
    dialect = session.get_bind().dialect.name
    return {"postgresql": postgresql.insert, "sqlite": sqlite.insert}[dialect]


def store_fixes(
    session: Session,
    drifter_id: int,
    items: Sequence[Fix | Rejected],
    *,
    protocol: str,
    now: datetime,
) -> IngestResult:
    """Insert the fixes not stored yet; the caller commits, then acknowledges."""
    keyed: dict[tuple[datetime, int], int] = {}  # key → index of its first item
    results: list[dict[str, Any]] = []
    for index, item in enumerate(items):
        if isinstance(item, Rejected):
            results.append({"index": index, "status": "rejected", "reason": item.reason})
            continue
        key = (item.t, NO_SEQ if item.seq is None else item.seq)
        results.append({"index": index, "status": "duplicate"})
        keyed.setdefault(key, index)
    fresh: set[tuple[datetime, int]] = set()
    keys = list(keyed)
    table = TelemetryFix.__table__
    # One statement, compiled once and cached, executed with many parameter sets: a
    # multi-row .values(rows) would be compiled anew for every request (seconds for 10,000).
    statement = (
        _insert(session)(table)
        .on_conflict_do_nothing(index_elements=["drifter_id", "t", "seq_key"])
        .returning(table.c.t, table.c.seq_key)
    )
    for start in range(0, len(keys), INSERT_CHUNK):
        chunk = keys[start : start + INSERT_CHUNK]
        rows = [_row(drifter_id, items[keyed[k]], protocol, now) for k in chunk]
        fresh.update((t, seq) for t, seq in session.execute(statement, rows))
    accepted = []
    for key in fresh:
        index = keyed[key]
        results[index]["status"] = "accepted"
        accepted.append(items[index])
    accepted.sort(key=lambda f: (f.t, NO_SEQ if f.seq is None else f.seq))
    return IngestResult(results, accepted)


def _as_fix(row: TelemetryFix) -> Fix:
    return Fix(
        t=row.t,
        lat=row.lat,
        lon=row.lon,
        mode=row.mode,
        seq=None if row.seq_key == NO_SEQ else row.seq_key,
        policy_sha=row.policy_sha,
        battery_v=row.battery_v,
        hdop=row.hdop,
        sats=row.sats,
    )


def fixes_query(drifter_id: int) -> Select:
    return (
        select(TelemetryFix)
        .where(TelemetryFix.drifter_id == drifter_id)
        .order_by(TelemetryFix.t, TelemetryFix.seq_key)
    )


def drifter_fixes(session: Session, drifter_id: int) -> list[Fix]:
    """All stored fixes of a drifter in fix-time order."""
    return [_as_fix(row) for row in session.scalars(fixes_query(drifter_id))]


# -- regions the fleet is judged by -----------------------------------------------------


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


# -- events -----------------------------------------------------------------------------


@dataclass(frozen=True)
class PolicyContext:
    """What a path choice's drifters are judged by: the policies the manifest serves (by
    window), decoded, and the area of the branch not taken. The same for every drifter of the
    choice, so a derivation run builds it once per (mission, path choice)."""

    served_sha: dict[str, str]
    policies: list[OnboardPolicy]
    wrong_branch: Any


def policy_context(
    session: Session, mission: Mission, choice: PathChoice, store: BlobStore
) -> PolicyContext:
    served = manifest_policies(session, mission, choice)
    _, wrong = branch_regions(mission)
    return PolicyContext(
        served_sha={name: p.sha256 for name, (_, p) in served.items()},
        policies=[decoded_policy(store, p.sha256) for _, p in served.values()],
        wrong_branch=wrong.get(choice.name),
    )


def derive_events(
    session: Session,
    drifter: Drifter,
    store: BlobStore,
    *,
    now: datetime,
    stale_after_s: float,
    context: PolicyContext | None = None,
) -> list[tuple[int, Event]]:
    """Recompute the drifter's events from all its fixes and bring the stored set in line:
    new events are added, events no longer raised are removed, acknowledgements are kept.
    Returns the events added, with their row ids. ``context`` is the drifter's path choice's, built when omitted."""
    fixes = drifter_fixes(session, drifter.id)
    if context is None:
        mission = session.get(Mission, drifter.mission_id)
        choice = session.get(PathChoice, drifter.path_choice_id)
        context = policy_context(session, mission, choice, store)
    events: list[Event] = []
    if fixes and context.policies:
        events = detect_events(
            fixes,
            policies=context.policies,
            wrong_branch=context.wrong_branch,
            served_sha=context.served_sha,
            now=now,
            stale_after_s=stale_after_s,
        )
    wanted = {(e.kind, e.t): e for e in events}
    stored = {
        (row.kind, row.t): row
        for row in session.scalars(select(FleetEvent).where(FleetEvent.drifter_id == drifter.id))
    }
    gone = [row.id for key, row in stored.items() if key not in wanted]
    if gone:
        session.execute(delete(FleetEvent).where(FleetEvent.id.in_(gone)))
    new = [event for key, event in wanted.items() if key not in stored]
    if not new:
        return []
    # ON CONFLICT DO NOTHING: another process deriving the same drifter at the same time
    # inserts the same events; each is added (and published) once.
    table = FleetEvent.__table__
    statement = (
        _insert(session)(table)
        .on_conflict_do_nothing(index_elements=["drifter_id", "kind", "t"])
        .returning(table.c.id, table.c.kind, table.c.t)
    )
    rows = [
        {"drifter_id": drifter.id, "kind": e.kind, "t": e.t, "detail": detail_json(e.detail),
         "created_at": now, "acknowledged_at": None, "acknowledged_by": None}
        for e in new
    ]  # fmt: skip
    inserted = {(kind, t): id_ for id_, kind, t in session.execute(statement, rows)}
    return [(inserted[e.kind, e.t], e) for e in new if (e.kind, e.t) in inserted]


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


# -- fleet summary ----------------------------------------------------------------------


TRACK_CACHE_SIZE = 20_000
"""Drifters' track summaries one process keeps for :func:`fleet_summary` (a few hundred bytes
each)."""


def _track_summary(session: Session, drifter_id: int, branches: dict[str, Any]) -> dict[str, Any]:
    """From a drifter's stored fixes: count, last fix, mode, battery, branch reached (the path
    choice whose own branch holds its latest fix there), time actuated."""
    fixes = drifter_fixes(session, drifter_id)
    last = fixes[-1] if fixes else None
    reached = None
    for fix in reversed(fixes):
        point = shapely.Point(fix.lon, fix.lat)
        hits = [name for name, area in branches.items() if area is not None and area.covers(point)]
        if hits:
            reached = hits[0]
            break
    return {
        "fixes": len(fixes),
        "last_fix": None if last is None else fix_json(last),
        "mode": None if last is None else last.mode,
        "battery_v": None if last is None else last.battery_v,
        "branch_reached": reached,
        "actuated_fraction": actuated_fraction(fixes),
    }


def fleet_summary(session: Session, mission_id: int | None, cache: LRU) -> list[dict[str, Any]]:
    """Per drifter: path choice, open alerts and its track summary (:func:`_track_summary`).

    ``cache`` keeps the track summaries by what they were computed from: fixes are only
    ever inserted, so a drifter's (fix count, largest fix id) changes exactly when its track
    does, and the branch areas' digest when the regions do. Every operator's dashboard polls
    this; with the cache a poll reads the tracks of the drifters that reported since, not
    every fix of the fleet (which made 20 dashboards saturate the API under 1,000 drifters).
    One cache per database: drifter ids mean nothing across databases.
    """
    query = select(Drifter).order_by(Drifter.id)
    if mission_id is not None:
        if session.get(Mission, mission_id) is None:
            raise NotFound(f"no mission with id {mission_id}")
        query = query.where(Drifter.mission_id == mission_id)
    drifters = session.scalars(query).all()
    ids = [d.id for d in drifters]
    fingerprints = {
        drifter_id: (count, last_id)
        for drifter_id, count, last_id in session.execute(
            select(TelemetryFix.drifter_id, func.count(), func.max(TelemetryFix.id))
            .where(TelemetryFix.drifter_id.in_(ids))
            .group_by(TelemetryFix.drifter_id)
        )
    }
    alerts: dict[int, dict[str, int]] = {}
    for drifter_id, kind, count in session.execute(
        select(FleetEvent.drifter_id, FleetEvent.kind, func.count())
        .where(FleetEvent.drifter_id.in_(ids), FleetEvent.acknowledged_at.is_(None))
        .group_by(FleetEvent.drifter_id, FleetEvent.kind)
    ):
        alerts.setdefault(drifter_id, {})[kind] = count
    choices = dict(
        session.execute(
            select(PathChoice.id, PathChoice.name).where(
                PathChoice.id.in_({d.path_choice_id for d in drifters})
            )
        ).all()
    )
    branches: dict[int, tuple[dict[str, Any], bytes]] = {}  # mission -> areas, their digest
    out = []
    for drifter in drifters:
        if drifter.mission_id not in branches:
            areas = branch_regions(session.get(Mission, drifter.mission_id))[0]
            shape = hashlib.sha256(
                b"|".join(
                    name.encode() + b"=" + (b"" if area is None else shapely.to_wkb(area))
                    for name, area in sorted(areas.items())
                )
            ).digest()
            branches[drifter.mission_id] = (areas, shape)
        areas, shape = branches[drifter.mission_id]
        key = (drifter.id, fingerprints.get(drifter.id, (0, None)), shape)
        track = cache.get(key, partial(_track_summary, session, drifter.id, areas))
        out.append(
            {
                "drifter_id": drifter.id,
                "name": drifter.name,
                "mission_id": drifter.mission_id,
                "path_choice": choices[drifter.path_choice_id],
                **track,
                "alerts": dict(sorted(alerts.get(drifter.id, {}).items())),
            }
        )
    return out


def fix_json(fix: Fix) -> dict[str, Any]:
    return {
        "t": fix.t.isoformat(),
        "lat": fix.lat,
        "lon": fix.lon,
        "mode": fix.mode,
        "seq": fix.seq,
        "policy_sha": fix.policy_sha,
        "battery_v": fix.battery_v,
        "hdop": fix.hdop,
        "sats": fix.sats,
    }
