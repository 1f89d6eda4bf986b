"""Telemetry: drifters post fixes (JSON, compact lines, NMEA, OsmAnd); operators read the fleet.

Ingest answers per fix ``accepted | duplicate | rejected: reason`` once the fixes are
committed. A database failure answers 503 with ``Retry-After`` and acknowledges nothing, so the
drifter resends and nothing already acknowledged is lost.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response, status
from fastapi.responses import JSONResponse, PlainTextResponse, StreamingResponse
from sqlalchemy import select
from sqlalchemy.exc import DBAPIError, InterfaceError, OperationalError
from sqlalchemy.orm import Session

from app.api.deps import (
    DB,
    Planner,
    RawBody,
    Reader,
    Viewer,
    authenticate_device,
    device_by_query_secret,
)
from app.api.errors import DATABASE_FULL, DATABASE_UNAVAILABLE, RETRY_AFTER_S, disk_full
from app.api.schemas import PathId, QueryId
from app.core.track import (
    drift_velocities,
    mode_segments,
    trajectory_netcdf,
    velocities_csv,
    velocities_geojson,
)
from app.db.models import Drifter, FleetEvent, utcnow
from app.services.errors import Forbidden, NotFound
from app.services.telemetry import drifter_fixes, fix_json, fleet_summary
from app.telemetry import MAX_FIXES_PER_REQUEST, decode, decode_osmand

router = APIRouter(tags=["telemetry"])
log = logging.getLogger(__name__)

TEXT_FORMATS = ("lines", "nmea")
FORMAT_HEADER = "X-Driftnav-Format"


def _unavailable(error: DBAPIError) -> JSONResponse:
    """503 with ``Retry-After`` whatever the database refused, so a drifter keeps its fixes and
    resends them: telemetry is never dropped on a server-side failure. An outage (server down,
    connection lost, disk full) is expected and says so; anything else the database refused is
    a server fault, logged with its traceback for the operator."""
    if not isinstance(error, OperationalError | InterfaceError):
        log.error("telemetry not stored: the database refused it", exc_info=error)
    problem = DATABASE_FULL if isinstance(error, OperationalError) and disk_full(error) else None
    return JSONResponse(
        {"detail": f"nothing was stored: {problem or DATABASE_UNAVAILABLE}"},
        status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
        headers={"Retry-After": RETRY_AFTER_S},
    )


def _ingest(
    request: Request, session: Session, drifter: Drifter, items: list, protocol: str
) -> dict[str, Any]:
    drifter_id, name = drifter.id, drifter.name
    session.rollback()  # hold no connection while the writer stores the fixes
    state = request.app.state
    result = state.ingest.store(drifter_id, items, protocol=protocol, now=datetime.now(UTC))
    if result.accepted:
        state.deriver.mark(drifter_id)
        for fix in result.accepted[-50:]:  # the live map needs the newest, not a backlog
            state.broker.publish("fix", {"drifter_id": drifter_id, "drifter": name,
                                         **fix_json(fix)})  # fmt: skip
    return {**result.counts(), "results": result.results}


def _text_reply(reply: dict[str, Any]) -> PlainTextResponse:
    """Compact answer for modems: ``OK <accepted> <duplicate> <rejected>``, then one line
    ``<index> <reason>`` per rejected item."""
    lines = [f"OK {reply['accepted']} {reply['duplicate']} {reply['rejected']}"]
    lines += [f"{r['index']} {r['reason']}" for r in reply["results"] if r["status"] == "rejected"]
    return PlainTextResponse("\n".join(lines) + "\n")


_JSON_FIX = {
    "type": "object",
    "required": ["t", "lat", "lon", "mode"],
    "properties": {
        "t": {"type": ["string", "number"], "description": "ISO 8601 with offset, or unix s."},
        "lat": {"type": "number", "minimum": -90, "maximum": 90},
        "lon": {"type": "number", "minimum": -180, "maximum": 180},
        "mode": {"enum": ["drift", "actuate"]},
        "seq": {"type": ["integer", "null"], "minimum": 0},
        "policy_sha": {"type": ["string", "null"], "pattern": "^[0-9a-f]{8,64}$"},
        "battery_v": {"type": ["number", "null"], "minimum": 0, "maximum": 100},
        "hdop": {"type": ["number", "null"], "minimum": 0, "maximum": 100},
        "sats": {"type": ["integer", "null"], "minimum": 0, "maximum": 255},
    },
}
_JSON_FIXES = {"type": "array", "items": _JSON_FIX, "maxItems": MAX_FIXES_PER_REQUEST}
TELEMETRY_BODY = {
    "description": "A JSON batch (a list of fixes or {fixes: [...]}), DN1 lines or NMEA 0183 "
    "(docs/telemetry-protocol.md); a bad fix is rejected alone, in the answer.",
    "required": True,
    "content": {
        "application/json": {
            "schema": {
                "anyOf": [
                    _JSON_FIXES,
                    {"type": "object", "required": ["fixes"], "properties": {"fixes": _JSON_FIXES}},
                ]
            }
        },
        "text/plain": {"schema": {"type": "string"}},
    },
}


@router.post(
    "/telemetry",
    openapi_extra={"requestBody": TELEMETRY_BODY},
    responses={
        200: {
            "description": "Per-fix results (JSON, or text for text formats).",
            "content": {"text/plain": {"schema": {"type": "string"}}},
        },
        503: {"description": "Database unavailable: nothing stored, resend (Retry-After)."},
    },
)
def post_telemetry(
    request: Request,
    session: DB,
    body: RawBody,
    format: Annotated[Literal["json", "lines", "nmea"] | None, Query()] = None,
    mode: Annotated[Literal["drift", "actuate"] | None, Query()] = None,
) -> Response:
    """Fixes of the authenticated drifter (bearer device secret or HMAC signature), as a
    JSON batch, compact lines or NMEA 0183 (``docs/telemetry-protocol.md``)."""
    try:
        drifter = authenticate_device(session, request, body)
        content_type = request.headers.get("content-type", "")
        decoded = decode(body, content_type, format, now=datetime.now(UTC), mode=mode)
        reply = _ingest(request, session, drifter, decoded.items, decoded.format)
    except DBAPIError as error:
        return _unavailable(error)
    # What the body was read as, so a client whose fixes are all rejected sees the guess.
    headers = {FORMAT_HEADER: decoded.format}
    if decoded.format in TEXT_FORMATS:
        response = _text_reply(reply)
        response.headers.update(headers)
        return response
    return JSONResponse({"format": decoded.format, **reply}, headers=headers)


def _osmand(request: Request, session: Session, body: bytes) -> Response:
    try:
        device_id, items = decode_osmand(dict(request.query_params), body or None,
                                         now=datetime.now(UTC))  # fmt: skip
        if request.headers.get("authorization") or "x-driftnav-signature" in request.headers:
            drifter = authenticate_device(session, request, body)
            if device_id != drifter.name:
                raise Forbidden(f"device id {device_id!r} is not this drifter ({drifter.name!r})")
        else:
            drifter = device_by_query_secret(session, request, device_id)
        reply = _ingest(request, session, drifter, items, "osmand")
    except DBAPIError as error:
        return _unavailable(error)
    return JSONResponse(reply)


_OSMAND_PARAMETERS = [
    {"name": name, "in": "query", "required": False, "schema": {"type": "string"},
     "description": description}
    for name, description in (
        ("id", "Device id: the drifter's secret, or its name when the request authenticates."),
        ("deviceid", "The same as id (both given must agree)."),
        ("lat", "Latitude, decimal degrees."),
        ("lon", "Longitude, decimal degrees."),
        ("location", "lat,lon instead of lat and lon."),
        ("timestamp", "Unix s (an integer from 2^31 on is ms) or ISO 8601; required."),
        ("hdop", "HDOP."),
        ("valid", "true or 1; anything else marks the fix invalid."),
        ("mode", "drift (default) or actuate."),
    )
]  # fmt: skip
"""The query the decoder reads (docs/telemetry-protocol.md); others (batt, speed, …) are
accepted and ignored. The route reads them as sent, so FastAPI neither checks nor lists them."""


@router.get("/telemetry/osmand", openapi_extra={"parameters": _OSMAND_PARAMETERS})
def osmand_query(request: Request, session: DB) -> Response:
    """The OsmAnd / Traccar Client protocol (query form). The device id is the drifter's
    secret; clients that can send headers may instead authenticate (bearer secret or HMAC
    signature) and give the drifter's name as the id."""
    return _osmand(request, session, b"")


@router.post("/telemetry/osmand", openapi_extra={"parameters": _OSMAND_PARAMETERS})
def osmand_post(request: Request, session: DB, body: RawBody) -> Response:
    """The OsmAnd / Traccar Client protocol (query, form or JSON body)."""
    return _osmand(request, session, body)


# -- reading ----------------------------------------------------------------------------


def _readable_drifter(session: Session, who, drifter_id: int) -> Drifter:
    if not who.may_read_drifter(drifter_id):
        raise Forbidden("a drifter may read only its own telemetry")
    drifter = session.get(Drifter, drifter_id)
    if drifter is None:
        raise NotFound(f"no drifter with id {drifter_id}")
    return drifter


@router.get("/drifters/{drifter_id}/fixes")
def list_drifter_fixes(
    drifter_id: PathId,
    session: DB,
    who: Reader,
    since: datetime | None = None,
    limit: int = Query(10_000, ge=1, le=100_000),
) -> list[dict[str, Any]]:
    """Stored fixes in fix-time order (``since``: fixes at or after that time)."""
    _readable_drifter(session, who, drifter_id)
    fixes = drifter_fixes(session, drifter_id)
    if since is not None:
        since = since if since.utcoffset() is not None else since.replace(tzinfo=UTC)
        fixes = [f for f in fixes if f.t >= since]
    return [fix_json(f) for f in fixes[:limit]]


@router.get("/drifters/{drifter_id}/segments")
def list_drifter_segments(drifter_id: PathId, session: DB, who: Reader) -> list[dict[str, Any]]:
    """Controller-mode segments in time order."""
    _readable_drifter(session, who, drifter_id)
    return [
        {"mode": s.mode, "start": s.start.isoformat(), "end": s.end.isoformat(),
         "fixes": len(s.fixes)}
        for s in mode_segments(drifter_fixes(session, drifter_id))
    ]  # fmt: skip


@router.get(
    "/drifters/{drifter_id}/velocities.{extension}",
    response_class=Response,
    responses={
        200: {"content": {"text/csv": {}, "application/geo+json": {}, "application/x-netcdf": {}}}
    },
)
def export_drift_velocities(
    drifter_id: PathId, extension: Literal["csv", "geojson", "nc"], session: DB, who: Reader
) -> Response:
    """Drift-only current estimates (2-element moving average, finite differences inside
    drift segments) as CSV, GeoJSON or a CF-1.6 trajectory NetCDF for assimilation."""
    drifter = _readable_drifter(session, who, drifter_id)
    fixes = drifter_fixes(session, drifter_id)
    velocities = drift_velocities(fixes) if fixes else None
    if extension == "nc":
        if not fixes:
            raise NotFound(f"drifter {drifter.name!r} has no fixes yet")
        data = trajectory_netcdf(drifter.name, fixes, velocities)
        return Response(data, media_type="application/x-netcdf")
    if velocities is None:
        raise NotFound(f"drifter {drifter.name!r} has no fixes yet")
    if extension == "csv":
        return Response(velocities_csv(velocities), media_type="text/csv")
    return Response(json.dumps(velocities_geojson(velocities)), media_type="application/geo+json")


@router.get("/events")
def list_events(
    session: DB,
    _: Viewer,
    drifter_id: QueryId = None,
    kind: str | None = Query(None, max_length=32),
    open_only: bool = Query(False, alias="open"),
    limit: int = Query(1000, ge=1, le=10_000),
) -> list[dict[str, Any]]:
    """Fleet events, newest first; ``open=true``: not acknowledged yet."""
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
    return [_event_json(row._mapping) for row in session.execute(query)]


_EVENTS = FleetEvent.__table__.c
EVENT_FIELDS = ("id", "drifter_id", "kind", "t", "detail", "acknowledged_at", "acknowledged_by")
EVENT_COLUMNS = tuple(_EVENTS[name] for name in EVENT_FIELDS)


def _event_json(event: Mapping[str, Any]) -> dict[str, Any]:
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


@router.post("/events/{event_id}/acknowledge")
def acknowledge_event(event_id: PathId, session: DB, token: Planner) -> dict[str, Any]:
    """Mark an event as seen to (it stays in the record)."""
    event = session.get(FleetEvent, event_id)
    if event is None:
        raise NotFound(f"no event with id {event_id}")
    if event.acknowledged_at is None:
        event.acknowledged_at, event.acknowledged_by = utcnow(), token.name
        session.commit()
    return _event_json({name: getattr(event, name) for name in EVENT_FIELDS})


@router.get("/fleet")
def get_fleet_summary(
    request: Request, session: DB, _: Viewer, mission_id: QueryId = None
) -> list[dict[str, Any]]:
    """Per drifter: last fix, mode, battery, path choice, branch reached, open alerts."""
    return fleet_summary(session, mission_id, request.app.state.fleet_tracks)


@router.get("/stream", response_class=StreamingResponse)
def stream_fleet(request: Request, _: Viewer) -> StreamingResponse:
    """Server-sent events: ``fix`` (each accepted fix) and ``event`` (each new fleet event)."""
    return StreamingResponse(
        request.app.state.broker.stream(),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )
