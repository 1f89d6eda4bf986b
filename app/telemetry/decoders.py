"""Telemetry decoders: raw request bytes in, checked fixes or per-item rejections out.

Pure parsing for the ingest endpoint (no web, database or queue code). Every decoder returns one
entry per input item, in input order: a :class:`~app.core.fixes.Fix` that passed
:func:`~app.core.fixes.check_fix`, or a :class:`~app.core.fixes.Rejected` whose ``index`` is the
entry's position in the returned list and whose reason names the item (``fix 2: …`` for JSON
elements, ``line 3: …`` for the physical line, from 1, of text protocols). A problem with the
request as a whole raises :class:`MalformedTelemetry`; a bad item never raises. Duplicates are
returned as sent: deduplication is the store's job. ``docs/telemetry-protocol.md`` specifies the
formats.
"""

from dataclasses import dataclass
from datetime import datetime

from app.telemetry.protocols.common import (
    MAX_FIXES_PER_REQUEST,
    MAX_LINE_BYTES,
    Item,
    MalformedTelemetry,
    text_lines,
)
from app.telemetry.protocols.jsonbatch import decode_json_batch
from app.telemetry.protocols.lines import PREFIX, crc16, decode_lines, encode_line
from app.telemetry.protocols.nmea import PROPRIETARY, decode_nmea, nmea_checksum
from app.telemetry.protocols.osmand import MAX_DEVICE_ID, decode_osmand

__all__ = [
    "FORMATS",
    "MAX_DEVICE_ID",
    "MAX_FIXES_PER_REQUEST",
    "MAX_LINE_BYTES",
    "PREFIX",
    "PROPRIETARY",
    "Decoded",
    "Item",
    "MalformedTelemetry",
    "crc16",
    "decode",
    "decode_json_batch",
    "decode_lines",
    "decode_nmea",
    "decode_osmand",
    "detect_format",
    "encode_line",
    "nmea_checksum",
]

FORMATS = ("json", "lines", "nmea")
_DETECT_LINES = 200
"""Data lines a text body's format is guessed from (the guess costs no more for a long body)."""


@dataclass(frozen=True)
class Decoded:
    """A decoded request: the format it was read as (declared or guessed) and its items."""

    format: str
    items: list[Item]
    guessed: bool


def detect_format(body: bytes, content_type: str) -> str:
    """The telemetry format of a body by its content type and, for text, its lines.

    ``application/json`` (or none) is ``json``. For ``text/plain`` the first
    :data:`_DETECT_LINES` data lines vote: one holding a ``$`` anywhere (an NMEA sentence,
    perhaps after binary noise a GPS receiver put in front of it) or starting with ``!``
    (AIS) votes NMEA, one starting with ``DN`` votes DN1; NMEA wins with more votes, else
    DN1 (whose reasons then say what is wrong with each line). A bad first line, such as a
    u-blox log's binary preamble glued to its first ``$GNRMC``, no longer decides alone.
    """
    kind = content_type.split(";")[0].strip().lower()
    if kind in ("application/json", ""):
        return "json"
    if kind != "text/plain":
        raise MalformedTelemetry(
            f"content type {kind[:60]!r} is not a telemetry format; send application/json or "
            "text/plain, or name it with ?format=json|lines|nmea"
        )
    nmea = dn1 = 0
    for count, (_, line) in enumerate(text_lines(body, "text/plain")):
        if count == _DETECT_LINES:
            break
        if "$" in line or line.startswith("!"):
            nmea += 1
        elif line.startswith("DN"):
            dn1 += 1
    return "nmea" if nmea > dn1 else "lines"


def decode(
    body: bytes,
    content_type: str,
    declared: str | None = None,
    *,
    now: datetime,
    mode: str | None = None,
) -> Decoded:
    """Decode a ``POST /telemetry`` body: as ``declared`` (``json``, ``lines`` or ``nmea``)
    or as :func:`detect_format` guesses from ``content_type`` and the body. ``mode`` is the
    controller mode of NMEA fixes before the first ``$PDNAV``."""
    if declared is not None and declared not in FORMATS:
        raise MalformedTelemetry(f"format must be one of {FORMATS}, got {str(declared)[:20]!r}")
    kind = declared or detect_format(body, content_type)
    if kind == "json":
        items = decode_json_batch(body, now=now)
    elif kind == "lines":
        items = decode_lines(body, now=now)
    else:
        items = decode_nmea(body, now=now, mode=mode)
    return Decoded(kind, items, guessed=declared is None)
