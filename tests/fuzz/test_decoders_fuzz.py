"""Fuzzing every telemetry decoder (issue 7, item 1): only the documented error, valid output.

Each decoder (JSON batch, DN1 lines, NMEA 0183, OsmAnd / Traccar Client query, form and JSON
forms) is fed arbitrary bytes and the golden samples of ``tests/telemetry/samples`` mutated
byte-wise (replace, insert, delete, duplicate, truncate) and structure-wise (a DN1 or NMEA line
edited and its checksum recomputed so the edit reaches the field parsers; a JSON value replaced by
an arbitrary JSON value). The property is the decoders' contract (``app.telemetry.decoders``): a
request-level problem raises :class:`MalformedTelemetry` and nothing else, a bad item becomes a
``Rejected`` whose ``index`` is its position and whose reason names the item, and every returned
``Fix`` is storable: finite lat/lon in range and not (0, 0), a UTC time from 2010 to five
minutes past the server clock, a known mode, in-range optional fields. Hypothesis runs
derandomized with bounded examples, so a CI run is reproducible and this file takes seconds.
"""

from __future__ import annotations

import json
import math
import re
from datetime import UTC, datetime, timedelta
from functools import reduce
from pathlib import Path
from urllib.parse import parse_qsl

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from app.core.fixes import EARLIEST, FUTURE_TOLERANCE, MAX_SEQ, MODES, Fix, Rejected
from app.telemetry.decoders import (
    MalformedTelemetry,
    crc16,
    decode_json_batch,
    decode_lines,
    decode_nmea,
    decode_osmand,
)

SAMPLES = Path(__file__).resolve().parents[1] / "telemetry" / "samples"
NOW = datetime(2026, 6, 1, 12, 0, tzinfo=UTC)
HEX = re.compile(r"[0-9a-f]{8,64}")
FUZZ = settings(
    max_examples=1000,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def sample(name: str) -> bytes:
    return (SAMPLES / name).read_bytes()


DN1 = sample("batch.dn1")
NMEA = sample("ublox_m8.nmea")
JSON_BATCH = sample("batch.json")
TRACCAR_JSON = sample("traccar_client.json")
OSMAND_QUERIES = [sample("osmand_query.txt"), sample("traccar_client_query.txt")]


# --- the contract -------------------------------------------------------------------------------


def assert_storable(fix: Fix) -> None:
    """What ``check_fix`` promises of every fix a decoder returns."""
    assert isinstance(fix.lat, float) and isinstance(fix.lon, float), fix
    assert math.isfinite(fix.lat) and math.isfinite(fix.lon), fix
    assert -90 <= fix.lat <= 90 and -180 <= fix.lon <= 180, fix
    assert (fix.lat, fix.lon) != (0, 0), fix
    assert isinstance(fix.t, datetime) and fix.t.utcoffset() == timedelta(0), fix
    assert EARLIEST <= fix.t <= NOW + FUTURE_TOLERANCE, fix
    assert fix.mode in MODES, fix
    assert fix.seq is None or (type(fix.seq) is int and 0 <= fix.seq <= MAX_SEQ), fix
    assert fix.policy_sha is None or HEX.fullmatch(fix.policy_sha), fix
    for value in (fix.battery_v, fix.hdop):
        assert value is None or (isinstance(value, float) and 0 <= value <= 100), fix
    assert fix.sats is None or (type(fix.sats) is int and 0 <= fix.sats <= 255), fix


def assert_items(items: list, item_name: str) -> list[Fix]:
    """One entry per item, each a storable fix or a rejection at its own index naming the
    item (``fix <i>: …`` or ``line <n>: …``); returns the fixes."""
    assert isinstance(items, list)
    for index, item in enumerate(items):
        if isinstance(item, Rejected):
            assert item.index == index, items
            assert isinstance(item.reason, str), item
            assert re.match(rf"{item_name} [0-9]+: .", item.reason), item
            if item_name == "fix":
                assert item.reason.startswith(f"fix {index}: "), item
        else:
            assert isinstance(item, Fix), item
            assert_storable(item)
    return [item for item in items if isinstance(item, Fix)]


def decoded(decode, body: bytes, item_name: str, **kwargs) -> list[Fix] | None:
    """``decode(body)``'s fixes after checking the contract, or None if it raised
    :class:`MalformedTelemetry` (with a message); any other exception fails the test."""
    try:
        items = decode(body, now=NOW, **kwargs)
    except MalformedTelemetry as error:
        assert str(error), "MalformedTelemetry without a message"
        return None
    return assert_items(items, item_name)


# --- mutations ----------------------------------------------------------------------------------


@st.composite
def mutated(draw, data: bytes, max_edits: int = 4) -> bytes:
    """``data`` with a few byte-level edits: replace, insert, delete, duplicate or truncate."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, max_edits))):
        kind = draw(st.sampled_from(["replace", "insert", "delete", "duplicate", "truncate"]))
        at = draw(st.integers(0, max(len(out) - 1, 0)))
        if kind == "replace" and out:
            out[at] = draw(st.integers(0, 255))
        elif kind == "insert":
            out[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif kind == "delete":
            del out[at : at + draw(st.integers(1, 16))]
        elif kind == "duplicate":
            out[at:at] = out[at : at + draw(st.integers(1, 64))]
        elif kind == "truncate":
            del out[at:]
    return bytes(out)


FIELD_TEXT = st.text(
    alphabet=st.sampled_from("0123456789.-+eE,*$ABCDEFNSWVadpsbhn#xZT: "), max_size=12
) | st.sampled_from(["", "-0", "9" * 20, "1e400", "nan", "inf", "99999999999", "00.0"])


@st.composite
def edited_lines(draw, body: bytes, reseal) -> bytes:
    """``body`` with fields of some lines replaced and the checksum recomputed by ``reseal``,
    so the edits get past the checksum to the field parsers."""
    lines = body.decode("latin-1").split("\n")
    for _ in range(draw(st.integers(1, 3))):
        number = draw(st.integers(0, len(lines) - 1))
        payload, star, _ = lines[number].rstrip("\r").rpartition("*")
        if not star:
            continue
        fields = payload.split(",")
        position = draw(st.integers(0, len(fields) - 1))
        if draw(st.booleans()):
            fields[position] = draw(FIELD_TEXT)
        else:
            fields.insert(position, draw(FIELD_TEXT))
        lines[number] = reseal(",".join(fields))
    return "\n".join(lines).encode("latin-1")


def dn1_seal(payload: str) -> str:
    return f"{payload}*{crc16(payload.encode('latin-1')):04X}"


def nmea_seal(payload: str) -> str:
    body = payload.removeprefix("$")
    checksum = reduce(lambda acc, byte: acc ^ byte, body.encode("latin-1"), 0)
    return f"${body}*{checksum:02X}"


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=30)
    | st.sampled_from(["2026-05-14T18:30:04Z", "2026-05-14 18:30", "1778783406", "9" * 30]),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def edited_json(draw, body: bytes) -> bytes:
    """``body`` (JSON) with a few values anywhere in its tree replaced by arbitrary JSON."""
    document = json.loads(body)
    for _ in range(draw(st.integers(1, 3))):
        node, path = document, []
        while isinstance(node, dict | list) and node and draw(st.booleans()):
            key = draw(
                st.sampled_from(sorted(node) if isinstance(node, dict) else range(len(node)))
            )
            path.append(key)
            node = node[key]
        replacement = draw(JSON_VALUES)
        if not path:
            document = replacement
            continue
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        parent[path[-1]] = replacement
    return json.dumps(document, allow_nan=True).encode()


# --- arbitrary input ----------------------------------------------------------------------------


@FUZZ
@given(st.binary(max_size=3000))
@example(b"")
@example(b"\xef\xbb\xbf")
@example(b"[" * 100_000)
@example(b'{"fixes": {}}')
@example(b"DN1," + b"9" * 600)
def test_arbitrary_bytes(body):
    decoded(decode_lines, body, "line")
    decoded(decode_nmea, body, "line")
    decoded(decode_nmea, body, "line", mode="actuate")
    decoded(decode_json_batch, body, "fix")
    try:
        device, items = decode_osmand({"id": "fuzz"}, body, now=NOW)
    except MalformedTelemetry:
        return
    assert isinstance(device, str) and device
    assert_items(items, "fix")


@FUZZ
@given(st.text(max_size=400))
def test_arbitrary_text(text):
    body = text.encode("utf-8", "surrogatepass")
    decoded(decode_lines, body, "line")
    decoded(decode_nmea, body, "line", mode="drift")
    decoded(decode_json_batch, body, "fix")


@FUZZ
@given(
    st.dictionaries(
        st.sampled_from(["id", "deviceid", "lat", "lon", "location", "timestamp", "hdop"])
        | st.sampled_from(["valid", "mode", "batt", "speed"])
        | st.text(max_size=6),
        st.text(max_size=40) | FIELD_TEXT,
        max_size=8,
    ),
    st.none() | st.binary(max_size=300) | JSON_VALUES.map(lambda v: json.dumps(v).encode()),
)
@example({"id": "x", "timestamp": "9" * 15, "lat": "1", "lon": "1"}, None)
@example({"id": "x", "timestamp": "2026-13-40T99:99", "lat": "1", "lon": "1"}, None)
@example({"id": "x", "location": ",,,", "timestamp": "1778783406"}, None)
@example({}, b'{"device_id": "x", "location": [1, null, {"coords": []}]}')
def test_arbitrary_osmand_requests(query, body):
    try:
        device, items = decode_osmand(query, body, now=NOW)
    except MalformedTelemetry as error:
        assert str(error)
        return
    assert isinstance(device, str) and 1 <= len(device) <= 64
    assert_items(items, "fix")


# --- mutated golden samples ---------------------------------------------------------------------


@FUZZ
@given(st.one_of(mutated(DN1), edited_lines(DN1, dn1_seal)))
def test_mutated_dn1_batch(body):
    fixes = decoded(decode_lines, body, "line")
    if fixes is not None:
        assert len(fixes) <= len(body.splitlines())


@FUZZ
@given(st.one_of(mutated(NMEA), edited_lines(NMEA, nmea_seal)), st.sampled_from([None, *MODES]))
def test_mutated_nmea_log(body, mode):
    decoded(decode_nmea, body, "line", mode=mode)


@FUZZ
@given(st.one_of(mutated(JSON_BATCH), edited_json(JSON_BATCH)))
def test_mutated_json_batch(body):
    decoded(decode_json_batch, body, "fix")


@FUZZ
@given(
    st.one_of(mutated(TRACCAR_JSON), edited_json(TRACCAR_JSON)),
    st.sampled_from([{}, {"id": "drifter-07"}, {"mode": "actuate"}, {"mode": "bogus"}]),
)
def test_mutated_traccar_client_json(body, query):
    try:
        _, items = decode_osmand(query, body, now=NOW)
    except MalformedTelemetry as error:
        assert str(error)
        return
    assert_items(items, "fix")


@FUZZ
@given(st.sampled_from(OSMAND_QUERIES).flatmap(mutated), st.booleans())
def test_mutated_osmand_query_and_form(raw, as_form):
    """The sample queries mutated, decoded as the route does it (query parameters parsed by
    the framework) and as a form body."""
    text = raw.decode("latin-1")
    query, body = ({}, raw) if as_form else (dict(parse_qsl(text, keep_blank_values=True)), None)
    try:
        _, items = decode_osmand(query, body, now=NOW)
    except MalformedTelemetry as error:
        assert str(error)
        return
    assert len(items) == 1
    assert_items(items, "fix")


def test_the_golden_samples_decode_to_fixes():
    """The mutations start from valid input: each sample decodes to its fixes (the NMEA log
    also to the rejection of its cold-start RMC, status V)."""
    for decode, body, name, count in (
        (decode_lines, DN1, "line", 4),
        (decode_nmea, NMEA, "line", 3),
        (decode_json_batch, JSON_BATCH, "fix", 3),
    ):
        assert len(assert_items(decode(body, now=NOW), name)) == count
    _, items = decode_osmand({}, TRACCAR_JSON, now=NOW)
    assert len(assert_items(items, "fix")) == 1
    for query in OSMAND_QUERIES:
        _, items = decode_osmand({}, query, now=NOW)
        assert len(assert_items(items, "fix")) == 1
