"""What operators (and a drifter, of itself) read of the fleet: a drifter's fixes, mode
segments and drift velocities, and the fleet's events; acknowledging an event."""

from __future__ import annotations

import json
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any, Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.track import (
    drift_velocities,
    mode_segments,
    trajectory_netcdf,
    velocities_csv,
    velocities_geojson,
)
from app.db.models import FleetEvent, utcnow
from app.services.drifters import get_drifter
from app.services.errors import NotFound
from app.services.tracks import drifter_fixes, fix_json

__all__ = [
    "EVENT_COLUMNS",
    "EVENT_FIELDS",
    "acknowledge_event",
    "event_json",
    "fixes_since",
    "list_events",
    "segments",
    "velocities_export",
]

_EVENTS = FleetEvent.__table__.c
EVENT_FIELDS = ("id", "drifter_id", "kind", "t", "detail", "acknowledged_at", "acknowledged_by")
EVENT_COLUMNS = tuple(_EVENTS[name] for name in EVENT_FIELDS)

MEDIA_TYPES = {"csv": "text/csv", "geojson": "application/geo+json", "nc": "application/x-netcdf"}


def fixes_since(
    *, session: Session, drifter_id: int, since: datetime | None, limit: int
) -> list[dict[str, Any]]:
    """Stored fixes in fix-time order (``since``: at or after that time; naive is UTC)."""
    get_drifter(session, drifter_id)
    fixes = drifter_fixes(session, drifter_id)
    if since is not None:
        since = since if since.utcoffset() is not None else since.replace(tzinfo=UTC)
        fixes = [f for f in fixes if f.t >= since]
    return [fix_json(f) for f in fixes[:limit]]


def segments(*, session: Session, drifter_id: int) -> list[dict[str, Any]]:
    """Controller-mode segments in time order."""
    get_drifter(session, drifter_id)
    return [
        {"mode": s.mode, "start": s.start.isoformat(), "end": s.end.isoformat(),
         "fixes": len(s.fixes)}
        for s in mode_segments(drifter_fixes(session, drifter_id))
    ]  # fmt: skip


def velocities_export(
    *, session: Session, drifter_id: int, extension: Literal["csv", "geojson", "nc"]
) -> tuple[bytes | str, str]:
    """Drift-only current estimates as CSV, GeoJSON or a CF-1.6 trajectory NetCDF, and the
    media type."""
    drifter = get_drifter(session, drifter_id)
    fixes = drifter_fixes(session, drifter_id)
    velocities = drift_velocities(fixes) if fixes else None
    if extension == "nc":
        if not fixes:
            raise NotFound(f"drifter {drifter.name!r} has no fixes yet")
        return trajectory_netcdf(drifter.name, fixes, velocities), MEDIA_TYPES["nc"]
    if velocities is None:
        raise NotFound(f"drifter {drifter.name!r} has no fixes yet")
    if extension == "csv":
        return velocities_csv(velocities), MEDIA_TYPES["csv"]
    return json.dumps(velocities_geojson(velocities)), MEDIA_TYPES["geojson"]


def event_json(event: Mapping[str, Any]) -> dict[str, Any]:
    """An event's :data:`EVENT_FIELDS` as the API gives them."""
    acknowledged = event["acknowledged_at"]
    return {
        "id": event["id"],
        "drifter_id": event["drifter_id"],
        "kind": event["kind"],
        "t": event["t"].isoformat(),
        "detail": event["detail"],
        "acknowledged_at": acknowledged and acknowledged.isoformat(),
        "acknowledged_by": event["acknowledged_by"],
    }


def list_events(
    *, session: Session, drifter_id: int | None, kind: str | None, open_only: bool, limit: int
) -> list[dict[str, Any]]:
    """Fleet events, newest first; ``open_only``: not acknowledged yet."""
    query = (
        select(*EVENT_COLUMNS)  # Core, plain rows: every open dashboard reloads up to 1,000
        .order_by(_EVENTS.t.desc(), _EVENTS.id.desc())
        .limit(limit)
    )
    if drifter_id is not None:
        query = query.where(_EVENTS.drifter_id == drifter_id)
    if kind is not None:
        query = query.where(_EVENTS.kind == kind)
    if open_only:
        query = query.where(_EVENTS.acknowledged_at.is_(None))
    return [event_json(row._mapping) for row in session.execute(query)]


def acknowledge_event(*, session: Session, event_id: int, by: str) -> dict[str, Any]:
    """Mark an event as seen to by ``by`` (once: the first acknowledgement stays)."""
    event = session.get(FleetEvent, event_id)
    if event is None:
        raise NotFound(f"no event with id {event_id}")
    if event.acknowledged_at is None:
        event.acknowledged_at, event.acknowledged_by = utcnow(), by
        session.commit()
    return event_json({name: getattr(event, name) for name in EVENT_FIELDS})
