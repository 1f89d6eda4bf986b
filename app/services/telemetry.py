"""Telemetry use cases: store decoded fixes exactly once, derive events, summarise the fleet.

Storage is idempotent: a fix is keyed by ``(drifter, t, seq_key)`` and inserted with
``ON CONFLICT DO NOTHING``, so a batch resent after a GSM drop changes nothing and reports its
fixes as duplicates. The request's transaction commits before anything is acknowledged, so an
acknowledged fix is never lost and a failed request stores nothing.

Derived data (segments, velocities, events) are pure functions of a drifter's stored fixes
(:mod:`app.core.track`), so late or repeated batches give the same answer as timely ones.
Events and the fleet summary resume from where they last stopped (:func:`tails_from`) and
read the whole track again only when a fix arrived before that point.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
import shapely
from sqlalchemy import and_, delete, func, or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from app.core.fixes import Fix, Rejected
from app.core.flow.tide import parse_epoch
from app.core.geometry import parse_regions
from app.core.mission import own_labels
from app.core.onboard import OnboardPolicy
from app.core.track import (
    ActuatedTime,
    Event,
    EventReplay,
    ReplayCheckpoint,
    fix_key,
    replay_events,
)
from app.db.models import Drifter, FleetEvent, Mission, PathChoice, TelemetryFix
from app.services.errors import NotFound
from app.services.manifest import manifest_policies
from app.services.policyfiles import LRU, decoded_policy
from app.store import BlobStore

__all__ = [
    "INSERT_CHUNK",
    "TRACK_CACHE_SIZE",
    "Derived",
    "IngestResult",
    "PolicyContext",
    "branch_regions",
    "derive_events",
    "detail_json",
    "drifter_fixes",
    "fix_json",
    "fixes_from",
    "fleet_summary",
    "policy_context",
    "store_fixes",
    "tails_from",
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
    if fresh:
        session.execute(
            update(Drifter)
            .where(Drifter.id == drifter_id)
            .values(fixes_stored=Drifter.fixes_stored + len(fresh))
        )
    accepted = []
    for key in fresh:
        index = keyed[key]
        results[index]["status"] = "accepted"
        accepted.append(items[index])
    accepted.sort(key=lambda f: (f.t, NO_SEQ if f.seq is None else f.seq))
    return IngestResult(results, accepted)


_FIXES = TelemetryFix.__table__.c
_DRIFTERS = Drifter.__table__.c
"""Table columns: statements of them alone are Core, their rows plain (no ORM loading), for
the reads every dashboard poll and derivation makes."""

FIX_COLUMNS = tuple(
    _FIXES[name]
    for name in ("t", "seq_key", "lat", "lon", "mode", "policy_sha", "battery_v", "hdop", "sats")
)
"""What a :class:`Fix` is made of."""


def _as_fix(row) -> Fix:
    """A row holding :data:`FIX_COLUMNS` (by name: ``Row.t`` is SQLAlchemy's own) as a Fix."""
    values = row._mapping
    seq = values["seq_key"]
    return Fix(
        t=values["t"],
        lat=values["lat"],
        lon=values["lon"],
        mode=values["mode"],
        seq=None if seq == NO_SEQ else seq,
        policy_sha=values["policy_sha"],
        battery_v=values["battery_v"],
        hdop=values["hdop"],
        sats=values["sats"],
    )


def drifter_fixes(session: Session, drifter_id: int) -> list[Fix]:
    """All stored fixes of a drifter in fix-time order."""
    rows = session.execute(
        select(*FIX_COLUMNS)
        .where(_FIXES.drifter_id == drifter_id)
        .order_by(_FIXES.t, _FIXES.seq_key)
    )
    return [_as_fix(row) for row in rows]


TAILS_PER_STATEMENT = 100
"""Drifters whose tails one statement of :func:`tails_from` reads (4 parameters each)."""

TrackCursor = tuple[tuple[datetime, int], int]
"""Where a reader of a track stopped: a fix's ``fix_key`` and how many fixes are before it."""


def tails_from(session: Session, cursors: dict[int, TrackCursor]) -> dict[int, list[Fix] | None]:
    """Per drifter id, its fixes ordered from the cursor's key on, in order, if exactly the
    cursor's count of its fixes are ordered before that key; None if not (a late fix arrived
    before it, or the drifter is gone: read the whole track).

    Each statement reads the fixes with their drifter's ``fixes_stored``, so both are of one
    snapshot: the fixes before a key are then ``fixes_stored`` minus those read, without
    reading them. One statement serves up to :data:`TAILS_PER_STATEMENT` drifters.
    """
    found: dict[int, list] = {drifter_id: [] for drifter_id in cursors}
    stored: dict[int, int] = {}
    items = list(cursors.items())
    for start in range(0, len(items), TAILS_PER_STATEMENT):
        ranges = [
            and_(
                _FIXES.drifter_id == drifter_id,
                _FIXES.t >= t,  # a range of the (drifter, t, seq_key) index
                or_(_FIXES.t > t, _FIXES.seq_key >= seq),
            )
            for drifter_id, ((t, seq), _) in items[start : start + TAILS_PER_STATEMENT]
        ]
        rows = session.execute(
            select(_FIXES.drifter_id, *FIX_COLUMNS, _DRIFTERS.fixes_stored)
            .join_from(TelemetryFix.__table__, Drifter.__table__)
            .where(or_(*ranges))
            .order_by(_FIXES.drifter_id, _FIXES.t, _FIXES.seq_key)
        )
        for row in rows:
            found[row.drifter_id].append(row)
            stored[row.drifter_id] = row.fixes_stored
    return {
        drifter_id: [_as_fix(row) for row in found[drifter_id]]
        if found[drifter_id] and count + len(found[drifter_id]) == stored[drifter_id]
        else None
        for drifter_id, (_, count) in cursors.items()
    }


def fixes_from(
    session: Session, drifter_id: int, key: tuple[datetime, int], count: int
) -> list[Fix] | None:
    """:func:`tails_from` of one drifter."""
    return tails_from(session, {drifter_id: (key, count)})[drifter_id]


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
        digest=_digest({**served_sha, "tidal_epoch": repr(tidal_epoch)}, {"wrong": wrong_branch}),
        tidal_epoch=tidal_epoch,
    )


def _digest(names: dict[str, str], areas: dict[str, Any]) -> bytes:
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


# -- fleet summary ----------------------------------------------------------------------


TRACK_CACHE_SIZE = 20_000
"""Drifters one process keeps a track summary for (:func:`fleet_summary`) and, in its event
deriver, a replay checkpoint for (a few hundred bytes each)."""


@dataclass(frozen=True)
class _Track:
    """A drifter's track summary (count, last fix, mode, battery, branch reached: the path
    choice whose own branch holds its latest fix there, time actuated) and what extends it."""

    count: int
    time: ActuatedTime
    reached: str | None

    def extended(self, later: Sequence[Fix], branches: dict[str, Any]) -> _Track:
        """With the fixes after ``time.last`` counted."""
        return _Track(
            self.count + len(later),
            self.time.extended(later),
            _branch_reached(later, branches) or self.reached,
        )

    def summary(self) -> dict[str, Any]:
        last = self.time.last
        return {
            "fixes": self.count,
            "last_fix": fix_json(last),
            "mode": last.mode,
            "battery_v": last.battery_v,
            "branch_reached": self.reached,
            "actuated_fraction": self.time.fraction,
        }


NO_TRACK = {
    "fixes": 0,
    "last_fix": None,
    "mode": None,
    "battery_v": None,
    "branch_reached": None,
    "actuated_fraction": 0.0,
}


def _branch_reached(fixes: Sequence[Fix], branches: dict[str, Any]) -> str | None:
    """The path choice whose own branch holds the latest of ``fixes`` that is in one (the
    first such choice in the mission's order where branches overlap; boundary included)."""
    if not fixes:
        return None
    lon = np.array([f.lon for f in fixes])
    lat = np.array([f.lat for f in fixes])
    latest, reached = -1, None
    for name, area in branches.items():
        if area is None:
            continue
        inside = np.flatnonzero(shapely.intersects_xy(area, lon, lat))
        if inside.size and inside[-1] > latest:
            latest, reached = int(inside[-1]), name
    return reached


def _whole_track(session: Session, drifter_id: int, branches: dict[str, Any]) -> _Track | None:
    """The drifter's track summary from all its fixes; None for a drifter without fixes."""
    fixes = drifter_fixes(session, drifter_id)
    if not fixes:
        return None
    time = ActuatedTime.at(fixes[0]).extended(fixes[1:])
    return _Track(len(fixes), time, _branch_reached(fixes, branches))


def fleet_summary(session: Session, mission_id: int | None, cache: LRU) -> list[dict[str, Any]]:
    """Per drifter: path choice, open alerts and its track summary (:class:`_Track`).

    ``cache`` keeps each drifter's track summary under the branch areas' digest: fixes are
    only ever inserted, so the summary holds while the drifter's ``fixes_stored`` is its
    count, and is otherwise extended by the fixes after its last one (read whole when a fix
    arrived before that). Every operator's dashboard polls this; a poll reads only the fixes
    that arrived since the last (reading every fix of the fleet made 20 dashboards saturate
    the API under 1,000 drifters). One cache per database: drifter ids mean nothing across
    databases; ``created_at`` tells a drifter from a deleted one whose id SQLite reuses.
    """
    query = select(
        _DRIFTERS.id, _DRIFTERS.name, _DRIFTERS.mission_id, _DRIFTERS.path_choice_id,
        _DRIFTERS.created_at, _DRIFTERS.fixes_stored,
    ).order_by(_DRIFTERS.id)  # fmt: skip
    if mission_id is not None:
        if session.get(Mission, mission_id) is None:
            raise NotFound(f"no mission with id {mission_id}")
        query = query.where(_DRIFTERS.mission_id == mission_id)
    drifters = session.execute(query).all()
    ids = [d.id for d in drifters]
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
    for mission in {d.mission_id for d in drifters}:
        areas = branch_regions(session.get(Mission, mission))[0]
        branches[mission] = (areas, _digest({}, areas))
    keys = {d.id: (d.id, d.created_at, branches[d.mission_id][1]) for d in drifters}
    tracks = {d.id: cache.find(keys[d.id]) for d in drifters}
    # The drifters that reported since: the summaries known are extended by the fixes after
    # their last (all such tails read at once), the others read whole.
    changed = [d for d in drifters if tracks[d.id] is None or tracks[d.id].count != d.fixes_stored]
    cursors = {
        d.id: (fix_key(tracks[d.id].time.last), tracks[d.id].count - 1)
        for d in changed
        if tracks[d.id] is not None
    }
    tails = tails_from(session, cursors)
    for drifter in changed:
        areas = branches[drifter.mission_id][0]
        tail = tails.get(drifter.id)
        if tail is not None:  # tail[0] is the last fix known
            tracks[drifter.id] = tracks[drifter.id].extended(tail[1:], areas)
        else:
            tracks[drifter.id] = _whole_track(session, drifter.id, areas)
        if tracks[drifter.id] is not None:
            cache.put(keys[drifter.id], tracks[drifter.id])
    out = []
    for drifter in drifters:
        known = tracks[drifter.id]
        track = NO_TRACK if known is None else known.summary()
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
