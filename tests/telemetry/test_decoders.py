"""Telemetry decoders: golden samples of each wire format, hostile input, DN1 round trips.

Golden samples are files in ``samples/`` written as the devices write them (a u-blox M8 NMEA log
with its TXT/GSV/VTG/GSA/GLL chatter, Traccar Client and OsmAnd queries, a Traccar Client JSON
body, a JSON batch, a DN1 batch); each decodes to exactly the listed fixes. Checksums in the
samples are verified here with implementations independent of the decoders'.
"""

from __future__ import annotations

import ast
import json
import math
import sys
from datetime import UTC, datetime, timedelta
from functools import reduce
from pathlib import Path
from urllib.parse import parse_qsl

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.core.fixes import EARLIEST, Fix, Rejected
from app.telemetry.decoders import (
    MAX_FIXES_PER_REQUEST,
    MAX_LINE_BYTES,
    MalformedTelemetry,
    crc16,
    decode_json_batch,
    decode_lines,
    decode_nmea,
    decode_osmand,
    encode_line,
)

SAMPLES = Path(__file__).parent / "samples"
NOW = datetime(2026, 6, 1, 12, 0, tzinfo=UTC)
T0 = datetime(2026, 5, 14, 18, 30, 4, tzinfo=UTC)
SHA = "3f9c2a7e"
SQL = "1' OR '1'='1'; DROP TABLE fixes;--"


def sample(name: str) -> bytes:
    return (SAMPLES / name).read_bytes()


def nmea(body: str) -> str:
    """``$body*hh`` with the XOR checksum, computed here independently of the decoder."""
    return f"${body}*{reduce(lambda acc, char: acc ^ ord(char), body, 0):02X}"


def crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE bit by bit, as firmware without a table computes it."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def dn1(payload: str) -> str:
    """A DN1 line with a correct checksum around ``payload`` (which may be nonsense)."""
    return f"{payload}*{crc16_bitwise(payload.encode('latin-1')):04X}"


def reasons(items: list[Fix | Rejected]) -> list[str]:
    return [item.reason for item in items if isinstance(item, Rejected)]


def only_rejection(items: list[Fix | Rejected]) -> str:
    assert len(items) == 1 and isinstance(items[0], Rejected), items
    return items[0].reason


# --- golden samples ---------------------------------------------------------------------------


def test_ublox_nmea_log_decodes_to_its_fixes():
    body = sample("ublox_m8.nmea")
    for line in body.decode("ascii").splitlines():  # the sample's own checksums are right
        assert line == nmea(line[1:-3])
    items = decode_nmea(body, now=NOW)
    assert items == [
        Rejected(0, "line 4: no fix (RMC status V)"),
        Fix(T0, 38 + 14.42610 / 60, -(121 + 31.22830 / 60), "drift", 41, SHA, None, 0.97, 9),
        Fix(
            T0 + timedelta(seconds=2),
            38 + 14.41987 / 60,
            -(121 + 31.22912 / 60),
            "drift",
            41,
            SHA,
            None,
            0.98,
            9,
        ),
        Fix(
            T0 + timedelta(seconds=4),
            38 + 14.41402 / 60,
            -(121 + 31.23145 / 60),
            "actuate",
            42,
            SHA,
            None,
            0.84,
            10,
        ),
    ]


def test_nmea_mode_from_the_request_parameter():
    body = b"\n".join(
        line for line in sample("ublox_m8.nmea").splitlines() if not line.startswith(b"$PDNAV")
    )
    items = decode_nmea(body, now=NOW, mode="actuate")
    fixes = [item for item in items if isinstance(item, Fix)]
    assert [(fix.mode, fix.seq, fix.policy_sha) for fix in fixes] == [("actuate", None, None)] * 3
    last_epoch = body[body.rindex(b"$GNRMC") :]
    assert "no controller mode" in only_rejection(decode_nmea(last_epoch, now=NOW))


def test_traccar_client_query_decodes_to_its_fix():
    query = dict(parse_qsl(sample("traccar_client_query.txt").decode().strip()))
    device, items = decode_osmand(query, None, now=NOW)
    assert device == "drifter-07"
    assert items == [Fix(T0, 38.240435, -121.520472, "drift")]


def test_osmand_query_with_milliseconds_and_hdop():
    query = dict(parse_qsl(sample("osmand_query.txt").decode().strip()))
    device, items = decode_osmand({**query, "mode": "actuate"}, b"", now=NOW)
    assert device == "osmand-pixel"
    assert items == [Fix(T0 + timedelta(seconds=2), 38.2403312, -121.5205152, "actuate", hdop=0.9)]


def test_traccar_client_json_body_decodes_to_its_fix():
    device, items = decode_osmand({}, sample("traccar_client.json"), now=NOW)
    assert device == "drifter-07"
    assert items == [Fix(T0 + timedelta(microseconds=512_000), 38.240435, -121.520472, "drift")]


def test_json_batch_decodes_to_its_fixes():
    items = decode_json_batch(sample("batch.json"), now=NOW)
    assert items == [
        Fix(T0, 38.240435, -121.520472, "drift", 41, SHA, 12.61, 0.97, 9),
        Fix(T0 + timedelta(seconds=2.5), 38.2403312, -121.5205152, "drift", 42),
        Fix(
            T0 + timedelta(seconds=4.25),
            38.240233,
            -121.5205242,
            "actuate",
            43,
            SHA,
            None,
            0.84,
            10,
        ),
    ]
    assert all(fix.t.tzinfo == UTC for fix in items)


def test_dn1_batch_decodes_to_its_fixes():
    body = sample("batch.dn1")
    assert b"\r\n" in body and b"\n" in body.replace(b"\r\n", b"")  # mixed line endings
    items = decode_lines(body, now=NOW)
    assert items == [
        Fix(T0, 38.240435, -121.520472, "drift", 41, SHA, 12.61, 0.97, 9),
        Fix(T0 + timedelta(seconds=2), 38.240331, -121.520515, "drift", 42, SHA, 12.61, 0.98, 9),
        Fix(
            T0 + timedelta(seconds=4.25),
            38.240233,
            -121.520524,
            "actuate",
            43,
            SHA,
            12.48,
            0.84,
            10,
        ),
        Fix(T0 + timedelta(seconds=6), 38.240151, -121.520601, "actuate", 44),
    ]
    assert body.decode().splitlines()[1:3] == [encode_line(fix) for fix in items[:2]]


# --- DN1 line protocol --------------------------------------------------------------------------

GOOD = Fix(T0, 38.240435, -121.520472, "drift", 41, SHA, 12.61, 0.97, 9)
LINE = encode_line(GOOD)


def test_crc16_is_ccitt_false():
    assert crc16(b"123456789") == 0x29B1  # the published check value of CRC-16/CCITT-FALSE
    assert crc16(LINE[: LINE.rindex("*")].encode()) == crc16_bitwise(LINE[:-5].encode())


def test_line_sizes_are_a_few_dozen_bytes():
    assert len(LINE) == 69  # typical: seq, 8-digit policy prefix, battery, HDOP, satellites
    assert len(encode_line(Fix(T0, 38.240435, -121.520472, "actuate"))) == 41  # minimum
    largest = Fix(
        datetime(2286, 11, 20, 17, 46, 39, 999000, tzinfo=UTC),  # 9999999999.999 s
        -89.999999,
        -179.999999,
        "actuate",
        2**63 - 1,
        "f" * 64,
        100.0,
        100.0,
        255,
    )
    assert len(encode_line(largest)) == 153 < MAX_LINE_BYTES


def test_encode_line_refuses_unstorable_fixes():
    with pytest.raises(ValueError, match="lat must be finite"):
        encode_line(Fix(T0, math.nan, 1.0, "drift"))
    with pytest.raises(ValueError, match="timezone-aware"):
        encode_line(Fix(datetime(2026, 5, 14), 38.0, -121.0, "drift"))


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (LINE[:-1] + ("0" if LINE[-1] != "0" else "1"), "does not match"),
        (LINE.replace("38240435", "38240436"), "does not match"),
        (LINE[:-5], "no checksum"),
        (LINE[:-2], "is not 4 hex digits"),
        (LINE[:30], "no checksum"),
        ("DN1", "no checksum"),
        (dn1("DN1,1778783404,38240435"), "needs t, lat, lon and mode"),
        (dn1("DN2,1778783404,38240435,-121520472,D"), "version DN2 is not supported"),
        (dn1("DN1,nan,38240435,-121520472,D"), "time 'nan' is not unix seconds"),
        (dn1("DN1,1e400,38240435,-121520472,D"), "time '1e400'"),
        (dn1("DN1,-1778783404,38240435,-121520472,D"), "is not unix seconds"),
        (dn1("DN1,1778783404,inf,-121520472,D"), "lat 'inf' is not integer microdegrees"),
        (dn1("DN1,1778783404,38.24,-121520472,D"), "lat '38.24'"),
        (dn1("DN1,1778783404,38240435,1e400,D"), "lon '1e400'"),
        (dn1("DN1,0,38240435,-121520472,D"), "before 2010"),
        (dn1("DN1,4102444800,38240435,-121520472,D"), "in the future"),  # 2100-01-01
        (dn1("DN1,1778783404,-121520472,38240435,D"), "lat -121.520472 is outside [-90, 90]"),
        (dn1("DN1,1778783404,91000000,-121520472,D"), "lat 91.0 is outside"),
        (dn1("DN1,1778783404,-0,-0,D"), "(0, 0)"),
        (dn1("DN1,1778783404,38240435,-121520472,X"), "mode 'X' is not D (drift) or A (actuate)"),
        (dn1("DN1,1778783404,38240435,-121520472,drift"), "mode 'drift'"),
        (dn1(f"DN1,1778783404,38240435,-121520472,{SQL}"), "mode"),
        (dn1(f"DN1,1778783404,38240435,-121520472,D,p{SQL}"), "policy_sha must be"),
        (dn1(f"DN1,1778783404,38240435,-121520472,D,s{SQL}"), "tag s"),
        (dn1(f"DN1,{SQL},38240435,-121520472,D"), "is not unix seconds"),
        (dn1("DN1,1778783404,38240435,-121520472,D,pABCDEF12"), "policy_sha must be"),
        (dn1("DN1,1778783404,38240435,-121520472,D,s1,s2"), "tag s appears twice"),
        (dn1("DN1,1778783404,38240435,-121520472,D,,s1"), "empty tag"),
        (dn1("DN1,1778783404,38240435,-121520472,D,S1"), "lower-case letter"),
        (dn1("DN1,1778783404,38240435,-121520472,D,s-1"), "tag s '-1' must be"),
        (dn1("DN1,1778783404,38240435,-121520472,D,s" + "9" * 20), "tag s"),
        (dn1("DN1,1778783404,38240435,-121520472,D,s9223372036854775808"), "seq must be"),
        (dn1("DN1,1778783404,38240435,-121520472,D,n256"), "sats 256 is outside"),
        (dn1("DN1,1778783404,38240435,-121520472,D,b100001"), "battery_v 100.001"),
        (dn1("DN1,1778783404,38240435,-121520472,D,hnan"), "tag h 'nan' must be"),
        (dn1("DN1,17787834\x0004,38240435,-121520472,D"), "byte 0x00 at column 13"),
        ("DN1,1778783404,38240435,-121520472,D,s4\u00e9" + "*0000", "not printable ASCII"),
        ("\u202eDN1,1778783404,38240435,-121520472,D*0000", "not a DN1 line"),
        ("$GNRMC,183004.00,A,3814.42610,N,12131.22830,W,,,140526,,,A*61", "not a DN1 line"),
        ("#DN1,1778783404,38240435,-121520472,D*0000", "neither a comment"),
        (SQL, "not a DN1 line"),
    ],
)
def test_bad_dn1_lines_are_rejected_with_the_reason(line, reason):
    text = f"# header\r\n\r\n{line}\r\n"
    items = decode_lines(text.encode("utf-8"), now=NOW)
    assert len(items) == 1 and isinstance(items[0], Rejected)
    assert items[0].index == 0 and items[0].reason.startswith("line 3: ")
    assert reason in items[0].reason


def test_dn1_reasons_are_specific():
    bad = LINE[:-4] + "0000"
    assert decode_lines(bad.encode(), now=NOW) == [
        Rejected(0, f"line 1: checksum 0000 does not match {LINE[-4:]} computed from the line")
    ]
    swapped = dn1("DN1,1778783404,91000000,-121520472,D")
    assert reasons(decode_lines(swapped.encode(), now=NOW)) == [
        "line 1: lat 91.0 is outside [-90, 90]"
    ]


def test_dn1_accepts_what_the_specification_allows():
    lines = [
        LINE.lower(),  # hex digits of the checksum in either case
        dn1("DN1,1778783404,38240435,-121520472,A,w17,zfuture-field"),  # unknown tags skipped
        dn1("DN1,1778783404.5,-0,5000000,D"),  # equator; -0 is 0
        dn1("DN1,1778783404,38240435,-121520472,D,p" + "a" * 64),
        "  " + LINE + " \t",
    ]
    items = decode_lines("\n".join(lines).encode(), now=NOW)
    assert reasons(items) == [f"line 1: not a DN1 line (starts with {LINE.lower()[:12]!r})"]
    assert items[1] == Fix(T0, 38.240435, -121.520472, "actuate")
    assert items[2].lat == 0 and math.copysign(1, items[2].lat) == 1
    assert items[2].t == T0 + timedelta(milliseconds=500)
    assert items[3].policy_sha == "a" * 64
    assert items[4] == GOOD


def test_dn1_checksum_hex_case_is_free():
    assert decode_lines((LINE[:-4] + LINE[-4:].lower()).encode(), now=NOW) == [GOOD]


def test_dn1_duplicates_and_mixed_line_endings_are_returned_as_sent():
    body = f"{LINE}\r\n{LINE}\n\n# again\r\n{LINE}".encode()
    assert decode_lines(body, now=NOW) == [GOOD, GOOD, GOOD]


def test_dn1_junk_bodies_reject_lines_not_the_request():
    body = b"\xff\xfe\x00junk\n" + LINE.encode() + b"\n\xc3\x28\n\x00\x00\n"
    items = decode_lines(body, now=NOW)
    assert len(items) == 4 and items[1] == GOOD
    assert [(item.index, item.reason[:7]) for item in items[::2] + items[3:]] == [
        (0, "line 1:"),
        (2, "line 3:"),
        (3, "line 4:"),
    ]
    assert decode_lines(b"\xef\xbb\xbf" + LINE.encode(), now=NOW) == [GOOD]  # UTF-8 BOM


def test_dn1_limits():
    at_limit = ("\n".join([LINE] * MAX_FIXES_PER_REQUEST) + "\n# trailing comment\n").encode()
    assert len(decode_lines(at_limit, now=NOW)) == MAX_FIXES_PER_REQUEST
    with pytest.raises(MalformedTelemetry, match="more than 10000 DN1 lines"):
        decode_lines(at_limit + LINE.encode(), now=NOW)
    longest = LINE + "," + "x" * (MAX_LINE_BYTES - len(LINE) - 1)
    assert len(decode_lines(longest.encode(), now=NOW)) == 1
    with pytest.raises(MalformedTelemetry, match="line 2 of the DN1 body is 513 bytes"):
        decode_lines(f"{LINE}\n{longest}x".encode(), now=NOW)
    with pytest.raises(MalformedTelemetry, match="LF or CRLF"):
        decode_lines("\r".join([LINE] * 10).encode(), now=NOW)  # old Mac line endings


def test_every_proper_prefix_of_a_line_is_rejected():
    for cut in range(1, len(LINE)):
        items = decode_lines(LINE[:cut].encode(), now=NOW)
        assert len(items) == 1 and isinstance(items[0], Rejected), (cut, items)


def test_every_single_byte_substitution_is_detected_or_harmless():
    """Exhaustive over one line: 255 substitutes at each of its 69 positions."""
    original = LINE.encode()
    for position in range(len(original)):
        for value in range(256):
            if value == original[position]:
                continue
            mutated = original[:position] + bytes([value]) + original[position + 1 :]
            items = decode_lines(mutated, now=NOW)
            fixes = [item for item in items if isinstance(item, Fix)]
            assert fixes == [] or items == [GOOD], (position, value, items)


fixes = st.builds(
    Fix,
    t=st.datetimes(
        min_value=EARLIEST.replace(tzinfo=None),
        max_value=NOW.replace(tzinfo=None),
        timezones=st.just(UTC),
    ),
    lat=st.floats(-90, 90).filter(lambda lat: abs(lat) > 1e-6),
    lon=st.floats(-180, 180),
    mode=st.sampled_from(["drift", "actuate"]),
    seq=st.none() | st.integers(0, 2**63 - 1),
    policy_sha=st.none() | st.text("0123456789abcdef", min_size=8, max_size=64),
    battery_v=st.none() | st.floats(0, 100),
    hdop=st.none() | st.floats(0, 100),
    sats=st.none() | st.integers(0, 255),
)


def assert_within_resolution(decoded: Fix, fix: Fix) -> None:
    assert abs(decoded.t - fix.t) <= timedelta(microseconds=500)
    assert decoded.t.microsecond % 1000 == 0
    assert abs(decoded.lat - fix.lat) <= 5e-7 + 1e-12
    assert abs(decoded.lon - fix.lon) <= 5e-7 + 1e-12
    assert (decoded.mode, decoded.seq, decoded.policy_sha, decoded.sats) == (
        fix.mode,
        fix.seq,
        fix.policy_sha,
        fix.sats,
    )
    for got, sent, step in (
        (decoded.battery_v, fix.battery_v, 1e-3),
        (decoded.hdop, fix.hdop, 1e-2),
    ):
        assert (got is None) == (sent is None)
        assert got is None or abs(got - sent) <= step / 2 + 1e-9


@settings(max_examples=300, deadline=None)
@given(st.lists(fixes, min_size=1, max_size=5))
def test_encoded_fixes_decode_back_within_the_resolution(batch):
    body = "\r\n".join(encode_line(fix) for fix in batch).encode()
    decoded = decode_lines(body, now=NOW + timedelta(seconds=1))
    assert len(decoded) == len(batch)
    for got, fix in zip(decoded, batch, strict=True):
        assert isinstance(got, Fix), got
        assert_within_resolution(got, fix)
        assert encode_line(got) == encode_line(fix)  # decoding is exact on the grid


@settings(max_examples=300, deadline=None)
@given(fixes, st.data())
def test_a_mutated_byte_is_detected_or_harmless(fix, data):
    line = encode_line(fix).encode()
    position = data.draw(st.integers(0, len(line) - 1))
    value = data.draw(st.integers(0, 255).filter(lambda v: v != line[position]))
    mutated = line[:position] + bytes([value]) + line[position + 1 :]
    items = decode_lines(mutated, now=NOW + timedelta(seconds=1))
    good = [item for item in items if isinstance(item, Fix)]
    assert good == [] or (len(items) == 1 and encode_line(good[0]) == line.decode())


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=2000))
def test_arbitrary_bytes_never_raise_anything_but_malformed(body):
    for decode in (decode_lines, decode_nmea, decode_json_batch):
        try:
            items = decode(body, now=NOW)
        except MalformedTelemetry:
            continue
        assert [item.index for item in items if isinstance(item, Rejected)] == [
            index for index, item in enumerate(items) if isinstance(item, Rejected)
        ]


# --- NMEA 0183 ----------------------------------------------------------------------------------

PDNAV = nmea(f"PDNAV,drift,41,{SHA}")
RMC = nmea("GNRMC,183004.00,A,3814.42610,N,12131.22830,W,0.512,182.33,140526,,,A")
GGA = nmea("GNGGA,183004.00,3814.42610,N,12131.22830,W,1,09,0.97,2.3,M,-32.1,M,,")
NMEA_FIX = Fix(T0, 38 + 14.42610 / 60, -(121 + 31.22830 / 60), "drift", 41, SHA, None, 0.97, 9)


def decode_sentences(*lines: str, mode: str | None = None) -> list[Fix | Rejected]:
    return decode_nmea("\r\n".join(lines).encode("utf-8"), now=NOW, mode=mode)


def rmc(**changes: str) -> str:
    """An RMC like :data:`RMC` with some fields replaced, checksum recomputed."""
    names = ("time", "status", "lat", "ns", "lon", "ew", "sog", "cog", "date", "mv", "mvew", "pos")
    values = dict(zip(names, RMC[7:-3].split(","), strict=True)) | changes
    return nmea("GNRMC," + ",".join(values.values()))


def gga(**changes: str) -> str:
    names = ("time", "lat", "ns", "lon", "ew", "quality", "sats", "hdop", "alt", "m", "sep", "m2")
    names += ("age", "station")
    values = dict(zip(names, GGA[7:-3].split(","), strict=True)) | changes
    return nmea("GNGGA," + ",".join(values.values()))


def test_rmc_and_gga_merge_in_either_order_and_rmc_alone_is_a_fix():
    assert decode_sentences(PDNAV, RMC, GGA) == [NMEA_FIX]
    assert decode_sentences(PDNAV, GGA, nmea("GPGSV,1,1,00"), RMC) == [NMEA_FIX]
    alone = Fix(T0, NMEA_FIX.lat, NMEA_FIX.lon, "drift", 41, SHA)
    assert decode_sentences(PDNAV, RMC) == [alone]
    assert decode_sentences(PDNAV, RMC, gga(hdop="", sats="")) == [alone]


def test_nmea_duplicates_are_returned_as_sent():
    assert decode_sentences(PDNAV, RMC, GGA, RMC, GGA) == [NMEA_FIX, NMEA_FIX]


def test_pdnav_applies_until_the_next_and_overrides_the_parameter():
    later = rmc(time="183006.00")
    items = decode_sentences(
        RMC, PDNAV, later, nmea("PDNAV,actuate,,"), rmc(time="183008.00"), mode="actuate"
    )
    assert [(item.mode, item.seq, item.policy_sha) for item in items] == [
        ("actuate", None, None),
        ("drift", 41, SHA),
        ("actuate", None, None),
    ]


@pytest.mark.parametrize(
    ("lines", "reason"),
    [
        ([PDNAV, RMC[:-1] + "0", GGA], "line 2: checksum 60 does not match 61"),
        ([PDNAV, RMC[:-3], GGA], "line 2: no checksum"),
        ([PDNAV, RMC[:40]], "line 2: no checksum"),
        ([PDNAV, RMC[:-1]], "is not 2 hex digits"),
        ([PDNAV, rmc(status="V"), gga(quality="0")], "line 2: no fix (RMC status V)"),
        ([PDNAV, rmc(pos="E")], "no GPS fix (RMC mode indicator 'E')"),
        ([PDNAV, rmc(pos="N"), GGA], "mode indicator 'N'"),
        ([PDNAV, RMC, gga(quality="0")], "line 3: no fix (GGA quality 0)"),
        ([PDNAV, RMC, gga(quality="6")], "GGA quality 6"),
        ([PDNAV, GGA], "line 2: GGA (18:30:04) has no RMC of the same time"),
        ([nmea("PDNAV,swim,1,"), RMC], "gives mode 'swim', not drift or actuate"),
        ([nmea(f"PDNAV,{SQL},1,"), RMC], "not drift or actuate"),
        ([nmea(f"PDNAV,drift,{SQL},"), RMC], "gives seq"),
        ([nmea(f"PDNAV,drift,1,{SQL}"), RMC], "policy_sha must be"),
        ([nmea("PDNAV,drift,1,"), PDNAV[:-1] + "0", RMC], "the $PDNAV on line 2 is unusable"),
        ([rmc(date="060180")], "before 2010"),  # the GPS epoch: a receiver without time
        ([rmc(date="010170")], "in the future"),  # two-digit years are 1980–2079
        ([rmc(date="060499")], "before 2010"),  # GPS week rollover: 1999
        ([rmc(date="010179")], "in the future"),  # 2079, the last year two digits reach
        ([rmc(date="310226")], "is not a valid date"),
        ([rmc(date=SQL.replace(",", ""))], "RMC date"),
        ([rmc(date="")], "RMC date"),
        ([rmc(time="256100.00")], "RMC time '256100.00' is not hhmmss.ss"),
        ([rmc(time="235960.00")], "RMC time"),  # leap second
        ([rmc(time="nan")], "RMC time 'nan'"),
        ([rmc(lat="nan")], "latitude 'nan' is not ddmm.mmmm"),
        ([rmc(lat="1e400")], "latitude '1e400'"),
        ([rmc(lat="12131.22830", lon="03814.42610")], "latitude '12131.22830' is not ddmm.mmmm"),
        ([rmc(lat="9100.0000")], "lat 91.0 is outside"),
        ([rmc(lat="3861.0000")], "has 61 minutes"),
        ([rmc(ns="X")], "hemisphere 'X' is not N or S"),
        ([rmc(lon="")], "no position (empty longitude)"),
        ([rmc(lat="0000.0000", ns="S", lon="00000.0000", ew="W")], "(0, 0)"),
        ([RMC, gga(hdop="inf")], "GGA HDOP 'inf' is not a number"),
        ([RMC, gga(sats="-1")], "satellite count"),
        ([nmea("GNRMC,183004.00,A,3814.42610,N")], "RMC has 4 fields"),
        ([nmea("GNGGA,183004.00,3814.42610,N"), RMC], "GGA has 3 fields"),
        ([nmea("GNRMC,183004.00,A,3814.4\x00610,N,12131.22830,W,,,140526,,,A")], "byte 0x00"),
        (["$GNRMC,183004.00,A,3814.42610,N,12131.22830,W,,,140526,,,A\u00e9*00"], "not printable"),
        (["GNRMC,183004.00,A,3814.42610,N,12131.22830,W,,,140526,,,A*61"], "not an NMEA sentence"),
        ([SQL], "not an NMEA sentence"),
        (["#$GNRMC"], "not an NMEA sentence"),
    ],
)
def test_bad_nmea_is_rejected_with_the_reason(lines, reason):
    items = decode_sentences(*lines, mode="drift")
    assert any(reason in text for text in reasons(items)), items


def test_a_corrupt_pdnav_rejects_the_fixes_until_the_next():
    items = decode_sentences(
        PDNAV,
        RMC,
        PDNAV[:-1] + "0",
        rmc(time="183006.00"),
        PDNAV,
        rmc(time="183008.00"),
        mode="drift",
    )
    assert [type(item).__name__ for item in items] == ["Fix", "Rejected", "Fix"]
    assert items[1] == Rejected(
        1,
        "line 4: the $PDNAV on line 3 is unusable: checksum 00 does not match 07 computed from the sentence",
    )


def test_other_sentences_are_skipped_whatever_their_state():
    junk = [
        nmea("GNVTG,182.33,T,,M,0.512,N,0.948,K,A")[:-1] + "0",  # wrong checksum
        "$GPGSV,3,1,11,05,41,302,38",  # truncated
        "$GPGSV,\u00e9\x00",  # unicode junk and NUL
        "$GNTXT,01,01,02," + SQL,
        "!AIVDM,1,1,,B,15M67FC000G?ufbE`FepT@3n00Sa,0*5C",
        "# logger restarted",
    ]
    assert decode_sentences(PDNAV, *junk, RMC, *junk, GGA) == [NMEA_FIX]


def test_a_corrupt_rmc_rejects_it_and_orphans_its_gga():
    items = decode_sentences(PDNAV, RMC.replace("3814", "3815"), GGA, rmc(time="183006.00"))
    assert items[:2] == [
        Rejected(0, "line 2: checksum 61 does not match 60 computed from the sentence"),
        Rejected(1, "line 3: GGA (18:30:04) has no RMC of the same time, and GGA has no date"),
    ]
    assert items[2] == Fix(T0 + timedelta(seconds=2), NMEA_FIX.lat, NMEA_FIX.lon, "drift", 41, SHA)


def test_every_proper_prefix_of_a_sentence_is_rejected_or_skipped():
    for cut in range(1, len(RMC)):
        items = decode_sentences(PDNAV, RMC[:cut])
        assert all(isinstance(item, Rejected) for item in items), (cut, items)


def test_nmea_limits_and_bad_mode_parameter():
    epoch = "\n".join([RMC, GGA])
    body = "\n".join([PDNAV] + [epoch] * MAX_FIXES_PER_REQUEST).encode()
    assert len(decode_nmea(body, now=NOW)) == MAX_FIXES_PER_REQUEST
    with pytest.raises(MalformedTelemetry, match="more than 10000 NMEA fixes"):
        decode_nmea(body + b"\n" + RMC.encode(), now=NOW)
    with pytest.raises(MalformedTelemetry, match="513 bytes"):
        decode_nmea(("$GPGSV," + "1" * 506).encode(), now=NOW)
    with pytest.raises(MalformedTelemetry, match="mode must be one of"):
        decode_nmea(RMC.encode(), now=NOW, mode=SQL)
    with pytest.raises(ValueError, match="timezone-aware"):
        decode_nmea(RMC.encode(), now=datetime(2026, 6, 1))


# --- OsmAnd / Traccar Client ------------------------------------------------------------------

QUERY = {"id": "drifter-07", "timestamp": "1778783404", "lat": "38.240435", "lon": "-121.520472"}
QUERY_FIX = Fix(T0, 38.240435, -121.520472, "drift")


def osmand_reason(**changes: str | None) -> str:
    query = {key: value for key, value in (QUERY | changes).items() if value is not None}
    device, items = decode_osmand(query, None, now=NOW)
    assert device == query.get("id", query.get("deviceid"))
    return only_rejection(items)


@pytest.mark.parametrize(
    ("query", "fix"),
    [
        ({"timestamp": "1778783404000"}, QUERY_FIX),
        (
            {"timestamp": "1778783404.25"},
            Fix(T0 + timedelta(seconds=0.25), 38.240435, -121.520472, "drift"),
        ),
        ({"timestamp": "2026-05-14T18:30:04Z"}, QUERY_FIX),
        ({"timestamp": "2026-05-14T11:30:04-07:00"}, QUERY_FIX),
        ({"timestamp": "2026-05-14 18:30:04"}, QUERY_FIX),  # Traccar's form; taken as UTC
        ({"lat": None, "lon": None, "location": "38.240435,-121.520472"}, QUERY_FIX),
        ({"id": None, "deviceid": "drifter-07"}, QUERY_FIX),
        ({"valid": "true", "batt": "nan", "accuracy": SQL, "speed": "1e400"}, QUERY_FIX),
        (
            {"valid": "1", "mode": "actuate", "hdop": "1.5"},
            Fix(T0, 38.240435, -121.520472, "actuate", hdop=1.5),
        ),
        ({"lat": "-0.0", "lon": "5"}, Fix(T0, 0.0, 5.0, "drift")),
    ],
)
def test_osmand_query_variants(query, fix):
    params = {key: value for key, value in (QUERY | query).items() if value is not None}
    assert decode_osmand(params, None, now=NOW) == ("drifter-07", [fix])


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"lat": "nan"}, "lat 'nan' is not a number"),
        ({"lon": "inf"}, "lon 'inf' is not a number"),
        ({"lat": "1e400"}, "lat must be finite"),
        ({"lat": "0x26"}, "lat '0x26'"),
        ({"lat": "3\u0668.24"}, "is not a number"),  # Arabic-Indic digit
        ({"lat": "38.24\x00"}, "is not a number"),
        ({"lat": SQL}, "is not a number"),
        ({"lat": "1_0"}, "is not a number"),
        ({"lat": "-121.520472", "lon": "38.240435"}, "lat -121.520472 is outside"),
        ({"lat": "-0", "lon": "-0.0"}, "(0, 0)"),
        ({"lat": None}, "lat '' is not a number"),
        ({"lat": None, "lon": None}, "no position"),
        ({"lat": None, "lon": None, "location": "38.24"}, "lon '' is not a number"),
        ({"timestamp": None}, "no timestamp"),
        ({"timestamp": "0"}, "before 2010"),
        ({"timestamp": "4102444800"}, "before 2010"),  # from 2^31 on, milliseconds (Traccar)
        ({"timestamp": "4102444800000"}, "in the future"),  # 2100, in milliseconds
        ({"timestamp": "2100-01-01T00:00:00Z"}, "in the future"),
        ({"timestamp": "1970-01-01T00:00:00Z"}, "before 2010"),
        ({"timestamp": "999999999999999"}, "is not unix seconds"),
        ({"timestamp": "9" * 40}, "is not ISO 8601"),
        ({"timestamp": SQL}, "is not ISO 8601"),
        ({"timestamp": "2026-02-30T00:00:00Z"}, "is not a valid time"),
        ({"timestamp": "nan"}, "is not ISO 8601"),
        ({"valid": "false"}, "marks the fix invalid"),
        ({"valid": "0"}, "marks the fix invalid"),
        ({"mode": SQL}, "mode must be one of"),
        ({"hdop": "-1"}, "hdop -1.0 is outside"),
    ],
)
def test_bad_osmand_queries_are_rejected_with_the_reason(changes, reason):
    assert reason in osmand_reason(**changes)


@pytest.mark.parametrize(
    ("query", "body", "message"),
    [
        ({"lat": "38.2"}, None, "names no device"),
        ({"id": ""}, None, "1–64 characters"),
        ({"id": "x" * 65}, None, "1–64 characters"),
        ({"id": "drifter\x00"}, None, "control characters"),
        ({"id": "a", "deviceid": "b"}, None, "several different device ids"),
        ({}, b'{"device_id": 7, "location": {}}', "device id must be text"),
        ({"id": "a"}, b'{"device_id": "b", "location": {}}', "several different"),
        ({}, b'{"device_id": "a"}', 'no "location"'),
        ({}, b'{"device_id": "a", "location": "here"}', 'no "location"'),
        ({}, b"[1, 2]", "names no device"),  # not an object, so not JSON: form data
        ({}, b"{[", "not JSON"),
        ({}, b"{" * 100_000, "not JSON|nested too deeply"),
        ({}, b"\xff\xfe{}", "unreadable"),
        ({}, b"&".join(b"k%d=1" % i for i in range(101)), "unreadable"),
    ],
)
def test_malformed_osmand_requests_raise(query, body, message):
    with pytest.raises(MalformedTelemetry, match=message):
        decode_osmand(query, body, now=NOW)


def test_osmand_returns_hostile_device_ids_verbatim_for_the_caller_to_bind():
    device, items = decode_osmand(QUERY | {"id": SQL}, None, now=NOW)
    assert device == SQL and items == [QUERY_FIX]


def test_osmand_form_body_and_query_together():
    body = "&".join(f"{key}={value}" for key, value in QUERY.items()).encode()
    assert decode_osmand({}, body, now=NOW) == ("drifter-07", [QUERY_FIX])
    assert decode_osmand({"mode": "actuate"}, body, now=NOW)[1][0].mode == "actuate"


def traccar_json(location: object, **extra: object) -> bytes:
    return json.dumps({"device_id": "drifter-07", "location": location, **extra}).encode()


LOCATION = json.loads(sample("traccar_client.json"))["location"]


@pytest.mark.parametrize(
    ("location", "reason"),
    [
        (["here"], "a location must be an object"),
        ({**LOCATION, "mock": True}, "mock (simulated) location"),
        ({**LOCATION, "coords": None}, "no coords"),
        ({key: value for key, value in LOCATION.items() if key != "coords"}, "no coords"),
        ({**LOCATION, "timestamp": None}, "no timestamp"),
        ({**LOCATION, "timestamp": "2100-01-01T00:00:00Z"}, "in the future"),
        ({**LOCATION, "timestamp": 0}, "before 2010"),
        ({**LOCATION, "timestamp": SQL}, "not ISO 8601"),
        ({**LOCATION, "timestamp": [1]}, "time must be ISO 8601 text or unix seconds"),
        ({**LOCATION, "coords": {"latitude": "38.2", "longitude": -121.5}}, "lat must be a number"),
        ({**LOCATION, "coords": {"latitude": 38.2}}, "lon must be a number, got NoneType"),
        ({**LOCATION, "coords": {"latitude": -121.5, "longitude": 38.2}}, "lat -121.5 is outside"),
    ],
)
def test_bad_traccar_client_locations_are_rejected(location, reason):
    device, items = decode_osmand({}, traccar_json(location), now=NOW)
    assert device == "drifter-07" and reason in only_rejection(items)


def test_traccar_client_json_nonfinite_and_batches():
    body = sample("traccar_client.json").replace(b'"latitude":38.240435', b'"latitude":NaN')
    assert "lat must be finite" in only_rejection(decode_osmand({}, body, now=NOW)[1])
    body = sample("traccar_client.json").replace(b'"latitude":38.240435', b'"latitude":1e400')
    assert "lat must be finite" in only_rejection(decode_osmand({}, body, now=NOW)[1])
    _, items = decode_osmand({"mode": "actuate"}, traccar_json([LOCATION, LOCATION, 5]), now=NOW)
    assert [type(item).__name__ for item in items] == ["Fix", "Fix", "Rejected"]
    assert items[0] == items[1] and items[0].mode == "actuate" and items[2].index == 2
    with pytest.raises(MalformedTelemetry, match="more than 10000 locations"):
        decode_osmand({}, traccar_json([LOCATION] * (MAX_FIXES_PER_REQUEST + 1)), now=NOW)


# --- JSON batch ---------------------------------------------------------------------------------

ITEM = {"t": "2026-05-14T18:30:04Z", "lat": 38.240435, "lon": -121.520472, "mode": "drift"}
ITEM_FIX = Fix(T0, 38.240435, -121.520472, "drift")


def batch_reason(**changes: object) -> str:
    body = json.dumps([ITEM | changes]).encode()
    return only_rejection(decode_json_batch(body, now=NOW))


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"t": None}, "fix 0: t missing"),
        ({"lat": None, "mode": None}, "fix 0: lat, mode missing"),
        ({"t": 0}, "before 2010"),
        ({"t": "1970-01-01T00:00:00Z"}, "before 2010"),
        ({"t": "2100-01-01T00:00:00Z"}, "in the future"),
        ({"t": 4102444800}, "in the future"),
        ({"t": 1e30}, "is not unix seconds"),
        ({"t": True}, "time must be ISO 8601 text or unix seconds, got bool"),
        ({"t": "2026-05-14T18:30:04"}, "has no UTC offset"),
        ({"t": "2026-13-14T18:30:04Z"}, "is not a valid time"),
        ({"t": "2026-05-14"}, "is not ISO 8601"),
        ({"t": SQL}, "is not ISO 8601"),
        ({"t": "2026-05-14T18:30:04Z\x00"}, "is not ISO 8601"),
        ({"lat": "38.24"}, "lat must be a number, got str"),
        ({"lat": 91.0}, "fix 0: lat 91.0 is outside [-90, 90]"),
        ({"lat": -121.520472, "lon": 38.240435}, "lat -121.520472 is outside"),
        ({"lat": -0.0, "lon": 0}, "(0, 0)"),
        ({"mode": SQL}, "mode must be one of"),
        ({"mode": "dr\u0131ft"}, "mode must be one of"),
        ({"mode": "drift\x00"}, "mode must be one of"),
        ({"policy_sha": SQL}, "policy_sha must be"),
        ({"policy_sha": 12345678}, "policy_sha must be"),
        ({"seq": -1}, "seq must be"),
        ({"seq": 1.0}, "seq must be"),
        ({"seq": SQL}, "seq must be"),
        ({"battery_v": "full"}, "battery_v must be a number"),
        ({"hdop": -0.5}, "hdop -0.5 is outside"),
        ({"sats": 9.5}, "sats must be an integer"),
    ],
)
def test_bad_json_fixes_are_rejected_with_the_reason(changes, reason):
    assert reason in batch_reason(**changes)


@pytest.mark.parametrize(
    ("literal", "reason"),
    [
        ("NaN", "lat must be finite"),
        ("Infinity", "lat must be finite"),
        ("-Infinity", "lat must be finite"),
        ("1e400", "lat must be finite"),
        ("1" * 5000, "lat must be finite"),  # beyond Python's int-from-text limit
    ],
)
def test_nonfinite_json_numbers_reject_the_fix_not_the_batch(literal, reason):
    text = json.dumps([ITEM, ITEM]).replace("38.240435", literal, 1)
    items = decode_json_batch(text.encode(), now=NOW)
    assert reason in items[0].reason and items[1] == ITEM_FIX


def test_json_batch_forms_and_duplicates():
    assert (
        decode_json_batch(json.dumps({"fixes": [ITEM, ITEM]}).encode(), now=NOW) == [ITEM_FIX] * 2
    )
    assert decode_json_batch(b"\xef\xbb\xbf[]", now=NOW) == []
    items = decode_json_batch(
        json.dumps([ITEM, 5, None, [ITEM], ITEM | {"t": 1778783404}]).encode(), now=NOW
    )
    assert reasons(items) == [
        "fix 1: must be an object with t, lat, lon and mode, got a number",
        "fix 2: must be an object with t, lat, lon and mode, got null",
        "fix 3: must be an object with t, lat, lon and mode, got a list",
    ]
    assert items[0] == items[4] == ITEM_FIX


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (b"\xff[]", "not UTF-8: byte 0xFF at offset 0"),
        ("[]".encode("utf-16"), "not UTF-8"),
        (b"", "not JSON"),
        (b"[{]", "not JSON"),
        (b"DN1,1778783404,38240435,-121520472,D*0000", "not JSON"),
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        (b'"fixes"', "got a string"),
        (b"42", "got a number"),
        (b"null", "got null"),
        (b'{"fix": []}', 'must hold a "fixes" list'),
        (b'{"fixes": {}}', 'must hold a "fixes" list'),
    ],
)
def test_malformed_json_batches_raise(body, message):
    with pytest.raises(MalformedTelemetry, match=message):
        decode_json_batch(body, now=NOW)


def test_json_batch_limit():
    at_limit = json.dumps([ITEM] * MAX_FIXES_PER_REQUEST).encode()
    assert len(decode_json_batch(at_limit, now=NOW)) == MAX_FIXES_PER_REQUEST
    with pytest.raises(MalformedTelemetry, match="more than 10000 fixes"):
        decode_json_batch(json.dumps([ITEM] * (MAX_FIXES_PER_REQUEST + 1)).encode(), now=NOW)


@settings(max_examples=200, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(
            ["id", "deviceid", "lat", "lon", "location", "timestamp", "hdop", "valid", "mode"]
        ),
        st.text(max_size=30),
    ),
    st.none() | st.binary(max_size=200),
)
def test_arbitrary_osmand_requests_never_raise_anything_but_malformed(query, body):
    try:
        device, items = decode_osmand(query, body, now=NOW)
    except MalformedTelemetry:
        return
    assert isinstance(device, str) and all(isinstance(item, Fix | Rejected) for item in items)


# --- layering -----------------------------------------------------------------------------------

DECODERS = Path(__file__).resolve().parents[2] / "app" / "telemetry"
DECODER_FILES = [
    DECODERS / "__init__.py",
    DECODERS / "decoders.py",
    *(DECODERS / "protocols").glob("*.py"),
]


@pytest.mark.parametrize("path", DECODER_FILES, ids=lambda path: path.name)
def test_decoders_are_pure_parsing(path):
    """Standard library, app.core and the decoders themselves: no web, database or queue code."""
    tree = ast.parse(path.read_text())
    modules = {
        alias.name
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
    }
    modules |= {
        node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module
    }
    outside = {
        name
        for name in modules
        if name.split(".")[0] not in sys.stdlib_module_names
        and not name.startswith(("app.core", "app.telemetry.protocols", "app.telemetry.decoders"))
        and name != "__future__"
    }
    assert outside == set()
