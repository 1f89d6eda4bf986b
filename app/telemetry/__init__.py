"""Fleet telemetry: decoders for the drifters' wire formats (see :mod:`app.telemetry.decoders`)."""

from app.telemetry.decoders import (
    FORMATS,
    MAX_FIXES_PER_REQUEST,
    Decoded,
    MalformedTelemetry,
    decode,
    decode_json_batch,
    decode_lines,
    decode_nmea,
    decode_osmand,
    encode_line,
)

__all__ = [
    "FORMATS",
    "MAX_FIXES_PER_REQUEST",
    "Decoded",
    "MalformedTelemetry",
    "decode",
    "decode_json_batch",
    "decode_lines",
    "decode_nmea",
    "decode_osmand",
    "encode_line",
]
