"""Drifters' tracks: store decoded fixes exactly once, and read them back.

Storage is idempotent: a fix is keyed by ``(drifter, t, seq_key)`` and inserted with
``ON CONFLICT DO NOTHING``, so a batch resent after a GSM drop changes nothing and reports its
fixes as duplicates. The request's transaction commits before anything is acknowledged, so an
acknowledged fix is never lost and a failed request stores nothing.

Readers resume from where they last stopped (:func:`tails_from`) and read the whole track
again only when a fix arrived before that point.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import and_, or_, select, update
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from app.core.fixes import Fix, FixVerdict, Rejected
from app.db.models import Drifter, TelemetryFix

__all__ = [
    "DRIFTER_COLUMNS",
    "INSERT_CHUNK",
    "TRACK_CACHE_SIZE",
    "IngestResult",
    "TrackCursor",
    "dialect_insert",
    "drifter_fixes",
    "fix_json",
    "fixes_from",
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
        out = dict.fromkeys(FixVerdict, 0)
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


def dialect_insert(session: Session):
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
            results.append({"index": index, "status": FixVerdict.REJECTED, "reason": item.reason})
            continue
        key = (item.t, NO_SEQ if item.seq is None else item.seq)
        results.append({"index": index, "status": FixVerdict.DUPLICATE})
        keyed.setdefault(key, index)
    fresh: set[tuple[datetime, int]] = set()
    keys = list(keyed)
    table = TelemetryFix.__table__
    # One statement, compiled once and cached, executed with many parameter sets: a
    # multi-row .values(rows) would be compiled anew for every request (seconds for 10,000).
    statement = (
        dialect_insert(session)(table)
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
        results[index]["status"] = FixVerdict.ACCEPTED
        accepted.append(items[index])
    accepted.sort(key=lambda f: (f.t, NO_SEQ if f.seq is None else f.seq))
    return IngestResult(results, accepted)


_FIXES = TelemetryFix.__table__.c
DRIFTER_COLUMNS = Drifter.__table__.c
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
            select(_FIXES.drifter_id, *FIX_COLUMNS, DRIFTER_COLUMNS.fixes_stored)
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


TRACK_CACHE_SIZE = 20_000
"""Drifters one process keeps a track summary for (:func:`app.services.fleet_summary.fleet_summary`)
and, in its event deriver, a replay checkpoint for (a few hundred bytes each)."""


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
