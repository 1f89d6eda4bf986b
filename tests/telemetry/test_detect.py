"""Telemetry from real clients (issue 13, 8): the format of a text body is guessed past a bad
first line, sentences after binary noise are read, and ``mock`` is refused in every OsmAnd form."""

from datetime import UTC, datetime
from pathlib import Path

import pytest

from app.core.fixes import Fix, Rejected
from app.telemetry import MalformedTelemetry, decode, decode_nmea, decode_osmand
from app.telemetry.decoders import detect_format, encode_line

SAMPLES = Path(__file__).parent / "samples"
NOW = datetime(2026, 6, 1, 12, 0, tzinfo=UTC)
UBX = bytes.fromhex("b562010758000000") + b"\x9a\x1f"  # a UBX-NAV frame's head, no LF


def ublox() -> bytes:
    return (SAMPLES / "ublox_m8.nmea").read_bytes()


def glued_to_first_fix(body: bytes) -> bytes:
    """The log with receiver noise glued to the first RMC that carries a fix."""
    lines = body.split(b"\n")
    first = next(
        i for i, line in enumerate(lines) if line.startswith(b"$GNRMC,") and b",A," in line
    )
    lines[first] = UBX + lines[first]
    return b"\n".join(lines[first:])


def test_a_ublox_log_opening_with_binary_noise_is_read_as_nmea():
    clean = ublox()
    clean_from_first_fix = b"$" + glued_to_first_fix(clean).split(b"$", 1)[1]
    noisy = glued_to_first_fix(clean)
    assert not noisy.startswith(b"$")
    decoded = decode(noisy, "text/plain", now=NOW)
    assert (decoded.format, decoded.guessed) == ("nmea", True)
    assert decoded.items == decode_nmea(clean_from_first_fix, now=NOW)
    assert any(isinstance(i, Fix) for i in decoded.items)


def test_noise_before_the_whole_log_and_a_comment_do_not_decide():
    body = UBX + b"\n# logged by a u-blox M8\n" + ublox()
    assert detect_format(body, "text/plain; charset=us-ascii") == "nmea"
    items = decode(body, "text/plain", now=NOW).items
    assert sum(isinstance(i, Fix) for i in items) == sum(
        isinstance(i, Fix) for i in decode_nmea(ublox(), now=NOW)
    )


def test_dn1_lines_stay_dn1_with_a_bad_first_line():
    fix = Fix(datetime(2026, 6, 1, 11, 0, tzinfo=UTC), 38.24, -121.52, "drift")
    body = b"\x00\xff garbage\n" + "\n".join(encode_line(fix) for _ in range(3)).encode()
    decoded = decode(body, "text/plain", now=NOW)
    assert decoded.format == "lines"
    assert isinstance(decoded.items[0], Rejected) and isinstance(decoded.items[1], Fix)


def test_declared_format_wins_and_unknown_types_are_refused():
    assert decode(ublox(), "text/plain", "lines", now=NOW).format == "lines"
    assert decode(b"[]", "", now=NOW).format == "json"
    with pytest.raises(MalformedTelemetry, match="not a telemetry format"):
        decode(b"x", "image/png", now=NOW)
    with pytest.raises(MalformedTelemetry, match="format must be one of"):
        decode(b"x", "text/plain", "xml", now=NOW)


QUERY = {"id": "d-1", "lat": "38.24", "lon": "-121.52", "timestamp": "1780300000"}


@pytest.mark.parametrize("mock", ["true", "True", "1"])
def test_mock_locations_are_refused_in_every_osmand_form(mock):
    json_body = (
        b'{"device_id": "d-1", "location": {"timestamp": 1780300000, "mock": true, '
        b'"coords": {"latitude": 38.24, "longitude": -121.52}}}'
    )
    plain_json = json_body.replace(b'"mock": true, ', b"")
    forms = [
        ({**QUERY, "mock": mock}, None),  # the query form (Traccar Client)
        ({"id": "d-1"}, f"lat=38.24&lon=-121.52&timestamp=1780300000&mock={mock}".encode()),
        ({}, json_body),
        ({"mock": mock}, plain_json),  # in the query of a JSON request
    ]
    for query, body in forms:
        _, items = decode_osmand(query, body, now=NOW)
        assert [type(i) for i in items] == [Rejected], (query, body)
        assert "mock (simulated) location" in items[0].reason
    _, items = decode_osmand({**QUERY, "mock": "false"}, None, now=NOW)
    assert isinstance(items[0], Fix)
