"""Telemetry: drifters post fixes (JSON, compact lines, NMEA, OsmAnd); operators read the fleet.

Ingest answers per fix ``accepted | duplicate | rejected: reason`` once the fixes are
committed. A database failure answers 503 with ``Retry-After`` and acknowledges nothing, so the
drifter resends and nothing already acknowledged is lost.
"""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query, Request, Response, status
from fastapi.responses import JSONResponse, PlainTextResponse, StreamingResponse

from app.api.deps import (
    DB,
    BrokerDep,
    DeriverDep,
    FleetTracksDep,
    IngestDep,
    Planner,
    RawBody,
    Reader,
    Viewer,
    authenticate_device,
    device_by_query_secret,
)
from app.api.errors import RETRY_AFTER_S, DatabaseError, database_problem, outage
from app.api.responses import GeoJSONResponse
from app.api.schemas import (
    DriftVelocities,
    EventOut,
    FixOut,
    FleetDrifter,
    PathId,
    QueryId,
    SegmentOut,
)
from app.core.fixes import FixVerdict
from app.services import fleet
from app.services.errors import Forbidden
from app.services.fleet_summary import fleet_summary
from app.services.ingest import ingest_fixes
from app.telemetry import MAX_FIXES_PER_REQUEST, decode, decode_osmand

router = APIRouter(tags=["telemetry"])
log = logging.getLogger(__name__)

TEXT_FORMATS = ("lines", "nmea")
FORMAT_HEADER = "X-Driftnav-Format"


def _unavailable(error: DatabaseError) -> JSONResponse:
    """503 with ``Retry-After`` whatever the database refused, so a drifter keeps its fixes and
    resends them: telemetry is never dropped on a server-side failure. An outage (server down,
    connection lost, disk full) is expected and says so; anything else the database refused is
    a server fault, logged with its traceback for the operator."""
    if not outage(error):
        log.error("telemetry not stored: the database refused it", exc_info=error)
    return JSONResponse(
        {"detail": f"nothing was stored: {database_problem(error)}"},
        status_code=status.HTTP_503_SERVICE_UNAVAILABLE,
        headers={"Retry-After": RETRY_AFTER_S},
    )


class Ingest:
    """What storing a request's fixes needs of the app (one dependency for the handlers)."""

    def __init__(self, writer: IngestDep, deriver: DeriverDep, broker: BrokerDep) -> None:
        self.writer, self.deriver, self.broker = writer, deriver, broker

    def __call__(self, session, drifter, items: list, protocol: str) -> dict[str, Any]:
        return ingest_fixes(
            session=session, writer=self.writer, deriver=self.deriver,
            publish=self.broker.publish, drifter=drifter, items=items, protocol=protocol,
        )  # fmt: skip


IngestionDep = Annotated[Ingest, Depends(Ingest)]


def _text_reply(reply: dict[str, Any]) -> PlainTextResponse:
    """Compact answer for modems: ``OK <accepted> <duplicate> <rejected>``, then one line
    ``<index> <reason>`` per rejected item."""
    lines = ["OK " + " ".join(str(reply[verdict]) for verdict in FixVerdict)]
    rejected = (r for r in reply["results"] if r["status"] == FixVerdict.REJECTED)
    lines += [f"{r['index']} {r['reason']}" for r in rejected]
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
    ingest: IngestionDep,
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
        reply = ingest(session, drifter, decoded.items, decoded.format)
    except DatabaseError as error:
        return _unavailable(error)
    # What the body was read as, so a client whose fixes are all rejected sees the guess.
    headers = {FORMAT_HEADER: decoded.format}
    if decoded.format in TEXT_FORMATS:
        response = _text_reply(reply)
        response.headers.update(headers)
        return response
    return JSONResponse({"format": decoded.format, **reply}, headers=headers)


def _osmand(request: Request, session, ingest: Ingest, body: bytes) -> Response:
    try:
        device_id, items = decode_osmand(dict(request.query_params), body or None,
                                         now=datetime.now(UTC))  # fmt: skip
        if request.headers.get("authorization") or "x-driftnav-signature" in request.headers:
            drifter = authenticate_device(session, request, body)
            if device_id != drifter.name:
                raise Forbidden(f"device id {device_id!r} is not this drifter ({drifter.name!r})")
        else:
            drifter = device_by_query_secret(session, request, device_id)
        reply = ingest(session, drifter, items, "osmand")
    except DatabaseError as error:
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
def osmand_query(request: Request, session: DB, ingest: IngestionDep) -> Response:
    """The OsmAnd / Traccar Client protocol (query form). The device id is the drifter's
    secret; clients that can send headers may instead authenticate (bearer secret or HMAC
    signature) and give the drifter's name as the id."""
    return _osmand(request, session, ingest, b"")


@router.post("/telemetry/osmand", openapi_extra={"parameters": _OSMAND_PARAMETERS})
def osmand_post(request: Request, session: DB, ingest: IngestionDep, body: RawBody) -> Response:
    """The OsmAnd / Traccar Client protocol (query, form or JSON body)."""
    return _osmand(request, session, ingest, body)


# -- reading ----------------------------------------------------------------------------


def _may_read(who, drifter_id: int) -> None:
    if not who.may_read_drifter(drifter_id):
        raise Forbidden("a drifter may read only its own telemetry")


@router.get("/drifters/{drifter_id}/fixes", response_model=list[FixOut])
def list_drifter_fixes(
    drifter_id: PathId,
    session: DB,
    who: Reader,
    since: datetime | None = None,
    limit: int = Query(10_000, ge=1, le=100_000),
) -> list[dict[str, Any]]:
    """Stored fixes in fix-time order (``since``: fixes at or after that time)."""
    _may_read(who, drifter_id)
    return fleet.fixes_since(session=session, drifter_id=drifter_id, since=since, limit=limit)


@router.get("/drifters/{drifter_id}/segments", response_model=list[SegmentOut])
def list_drifter_segments(drifter_id: PathId, session: DB, who: Reader) -> list[dict[str, Any]]:
    """Controller-mode segments in time order."""
    _may_read(who, drifter_id)
    return fleet.segments(session=session, drifter_id=drifter_id)


@router.get(
    "/drifters/{drifter_id}/velocities.{extension}",
    response_class=GeoJSONResponse,
    response_model=DriftVelocities,
    responses={
        200: {
            "description": "GeoJSON (.geojson), CSV (.csv) or a CF-1.6 NetCDF (.nc).",
            "content": {
                "text/csv": {"schema": {"type": "string"}},
                "application/x-netcdf": {"schema": {"type": "string", "format": "binary"}},
            },
        }
    },
)
def export_drift_velocities(
    drifter_id: PathId, extension: Literal["csv", "geojson", "nc"], session: DB, who: Reader
) -> Response:
    """Drift-only current estimates (2-element moving average, finite differences inside
    drift segments) as CSV, GeoJSON or a CF-1.6 trajectory NetCDF for assimilation."""
    _may_read(who, drifter_id)
    data, media_type = fleet.velocities_export(
        session=session, drifter_id=drifter_id, extension=extension
    )
    return Response(data, media_type=media_type)


@router.get("/events", response_model=list[EventOut])
def list_events(
    session: DB,
    _: Viewer,
    drifter_id: QueryId = None,
    kind: str | None = Query(None, max_length=32),
    open_only: bool = Query(False, alias="open"),
    limit: int = Query(1000, ge=1, le=10_000),
) -> list[dict[str, Any]]:
    """Fleet events, newest first; ``open=true``: not acknowledged yet."""
    return fleet.list_events(
        session=session, drifter_id=drifter_id, kind=kind, open_only=open_only, limit=limit
    )


@router.post("/events/{event_id}/acknowledge", response_model=EventOut)
def acknowledge_event(event_id: PathId, session: DB, token: Planner) -> dict[str, Any]:
    """Mark an event as seen to (it stays in the record)."""
    return fleet.acknowledge_event(session=session, event_id=event_id, by=token.name)


@router.get("/fleet", response_model=list[FleetDrifter])
def get_fleet_summary(
    session: DB, tracks: FleetTracksDep, _: Viewer, mission_id: QueryId = None
) -> list[dict[str, Any]]:
    """Per drifter: last fix, mode, battery, path choice, branch reached, open alerts."""
    return fleet_summary(session=session, mission_id=mission_id, cache=tracks)


@router.get("/stream", response_class=StreamingResponse)
def stream_fleet(broker: BrokerDep, _: Viewer) -> StreamingResponse:
    """Server-sent events: ``fix`` (each accepted fix) and ``event`` (each new fleet event)."""
    return StreamingResponse(
        broker.stream(),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )
