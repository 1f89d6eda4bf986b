"""Fleet telemetry: decoders for the drifters' wire formats (see :mod:`app.telemetry.decoders`)."""

from app.telemetry.decoders import (
    MAX_FIXES_PER_REQUEST,
    MalformedTelemetry,
    decode_json_batch,
    decode_lines,
    decode_nmea,
    decode_osmand,
    encode_line,
)

__all__ = [
    "MAX_FIXES_PER_REQUEST",
    "MalformedTelemetry",
    "decode_json_batch",
    "decode_lines",
    "decode_nmea",
    "decode_osmand",
    "encode_line",
]
