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

from app.telemetry.protocols.common import (
    MAX_FIXES_PER_REQUEST,
    MAX_LINE_BYTES,
    Item,
    MalformedTelemetry,
)
from app.telemetry.protocols.jsonbatch import decode_json_batch
from app.telemetry.protocols.lines import PREFIX, crc16, decode_lines, encode_line
from app.telemetry.protocols.nmea import PROPRIETARY, decode_nmea, nmea_checksum
from app.telemetry.protocols.osmand import MAX_DEVICE_ID, decode_osmand

__all__ = [
    "MAX_DEVICE_ID",
    "MAX_FIXES_PER_REQUEST",
    "MAX_LINE_BYTES",
    "PREFIX",
    "PROPRIETARY",
    "Item",
    "MalformedTelemetry",
    "crc16",
    "decode_json_batch",
    "decode_lines",
    "decode_nmea",
    "decode_osmand",
    "encode_line",
    "nmea_checksum",
]
