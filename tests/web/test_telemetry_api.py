"""Telemetry ingest and reading through the API (issue 5), on SQLite and PostgreSQL.

Every format is posted as a drifter would (JSON batch, DN1 lines, NMEA, OsmAnd/Traccar); the
answers are checked per fix and against the rows stored. A database failure is made real (the
fixes table renamed away by another connection, a trigger refusing one row of the second
INSERT chunk, PostgreSQL refusing connections): the request answers 503 with Retry-After and
stores nothing, and its resend is accepted. Permuted and duplicated batches must give the same
stored fixes, segments, velocity CSV (byte for byte) and events.

The helpers (posting, reading back, solving) are in tests/support/telemetry.py, shared with
test_device_auth.py, test_fleet_api.py and others.
"""

import dataclasses
import io
import json
import random
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
import xarray as xr
from sqlalchemy import create_engine, func, select, text
from sqlalchemy.engine import make_url

from app.core.fixes import Fix, check_fix
from app.db.models import Drifter
from app.services.tracks import INSERT_CHUNK
from app.telemetry import MAX_FIXES_PER_REQUEST, encode_line
from app.telemetry.protocols.lines import crc16
from tests.support.telemetry import (
    API,
    as_json,
    as_lines,
    content,
    derive,
    device,
    events,
    fix_at,
    fixes_of,
    lonlat,
    mission_with_drifter,
    post_json,
    post_text,
    register,
    row_of,
    seconds_ago,
    served_sha,
    solve,
    statuses,
    stored,
    text_reply,
    track,
)
from tests.support.webtools import create_channel_mission

# -- ingest per format ------------------------------------------------------------------


def test_json_batch_reports_each_fix_and_a_resend_changes_nothing(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    t0 = seconds_ago(600)
    late, early = fix_at(0, 700, t0 + timedelta(seconds=10)), fix_at(0, 712, t0)
    full = fix_at(2, 690, t0 + timedelta(seconds=12), "actuate", seq=7,
                  policy_sha="3f9c2a7e", battery_v=12.61, hdop=0.97, sats=9)  # fmt: skip
    same_t_other_seq = dataclasses.replace(late, seq=3)
    batch = [
        as_json(late),
        as_json(early),  # out of order within the batch
        as_json(late),  # repeated within the batch
        {**as_json(early), "lat": 91.0},
        {**as_json(early), "mode": "swim"},
        {**as_json(early), "t": "2100-01-01T00:00:00Z"},
        as_json(same_t_other_seq),  # same time, another seq: another fix
        as_json(full),
        {**as_json(early), "t": "2026-05-14T18:30:04"},  # no offset: zone unknown
    ]
    r = post_json(service, secret, {"fixes": batch})
    assert r.status_code == 200, r.text
    reply = r.json()
    assert statuses(reply) == ["accepted", "accepted", "duplicate", "rejected", "rejected",
                               "rejected", "accepted", "accepted", "rejected"]  # fmt: skip
    reasons = {x["index"]: x["reason"] for x in reply["results"] if x["status"] == "rejected"}
    assert reasons[3] == "fix 3: lat 91.0 is outside [-90, 90]"
    assert reasons[4].startswith("fix 4: mode must be one of") and "swim" in reasons[4]
    assert reasons[5].startswith("fix 5: time 2100-01-01T00:00:00+00:00 is in the future")
    assert "no UTC offset" in reasons[8]
    assert all("reason" not in x for x in reply["results"] if x["status"] != "rejected")

    rows = stored(service, did)
    assert content(rows) == [row_of(f) for f in (late, early, same_t_other_seq, full)]
    assert {r["protocol"] for r in rows} == {"json"}
    # Read back in fix-time order, then seq (a fix without seq first).
    assert fixes_of(service, did, secret) == [
        {"t": f.t.isoformat(), "lat": f.lat, "lon": f.lon, "mode": f.mode, "seq": f.seq,
         "policy_sha": f.policy_sha, "battery_v": f.battery_v, "hdop": f.hdop, "sats": f.sats}
        for f in (early, late, same_t_other_seq, full)
    ]  # fmt: skip

    # The same batch again (a GSM drop lost the answer): nothing new, rejections unchanged.
    again = post_json(service, secret, {"fixes": batch}).json()
    assert statuses(again) == ["duplicate", "duplicate", "duplicate", "rejected", "rejected",
                               "rejected", "duplicate", "duplicate", "rejected"]  # fmt: skip
    assert [(x.get("reason") or "").split(" (server time")[0] for x in again["results"]] == [
        (x.get("reason") or "").split(" (server time")[0] for x in reply["results"]
    ]
    assert stored(service, did) == rows  # received_at included: the rows were not touched

    # Fixes older than everything stored are accepted and read back in place.
    older = [fix_at(0, 730, t0 - timedelta(seconds=20)), fix_at(0, 720, t0 - timedelta(seconds=8))]
    assert statuses(post_json(service, secret, [as_json(f) for f in older]).json()) == [
        "accepted", "accepted",
    ]  # fmt: skip
    times = [f["t"] for f in fixes_of(service, did, secret)]
    assert times == sorted(times) and len(times) == 6
    assert times[:2] == [f.t.isoformat() for f in older]


def test_dn1_lines_answer_in_compact_text(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    t0 = seconds_ago(300)
    fixes = track([0, 0, 4, 8], "ddaa", t0, policy_sha="3f9c2a7e", battery_v=12.48, sats=9)
    good = [encode_line(f) for f in fixes]
    payload = "DN2" + good[0][3:].split("*")[0]
    dn2 = f"{payload}*{crc16(payload.encode()):04X}"  # a well-formed line of a later version
    flipped = good[2][:-1] + ("0" if good[2][-1] != "0" else "1")  # checksum off by one digit
    body = (
        "# drifter d-01\r\n"
        f"{good[0]}\r\n"
        "\n"
        f"{good[1]}\n"
        f"{good[1]}\n"  # resent line
        f"{flipped}\n"
        f"{good[3][:-7]}\n"  # truncated before the checksum
        f"{dn2}\n"
        f"{good[3]}\n"
    )
    r = post_text(service, secret, body)  # text/plain, not NMEA: DN1
    (counts, reasons) = text_reply(r)
    assert counts == (3, 1, 3)
    assert set(reasons) == {3, 4, 5}
    assert reasons[3].startswith("line 6: checksum")
    assert reasons[4].startswith("line 7: no checksum")
    assert reasons[5].startswith("line 8: protocol version DN2 is not supported")
    rows = stored(service, did)
    assert [r["seq_key"] for r in rows] == [0, 1, 3] and {r["protocol"] for r in rows} == {"lines"}
    for row, fix in zip(rows, (fixes[0], fixes[1], fixes[3]), strict=True):
        assert row["t"] == fix.t and row["mode"] == fix.mode
        assert row["lat"] == pytest.approx(fix.lat, abs=1e-12)
        assert row["lon"] == pytest.approx(fix.lon, abs=1e-12)
        assert (row["policy_sha"], row["battery_v"], row["sats"]) == ("3f9c2a7e", 12.48, 9)

    again = post_text(service, secret, body)
    assert text_reply(again) == ((0, 4, 3), reasons)
    assert stored(service, did) == rows

    # Without a content type the body would be JSON; ?format=lines names it.
    lone = encode_line(fixes[2]) + "\n"
    r = service.client.post(f"{API}/telemetry", content=lone.encode(), headers=device(secret))
    assert r.status_code == 400 and "not JSON" in r.json()["detail"]
    r = service.client.post(
        f"{API}/telemetry",
        content=lone.encode(),
        params={"format": "lines"},
        headers=device(secret),
    )
    assert text_reply(r) == ((1, 0, 0), {})
    # A content type that is no telemetry format is refused, naming the way out.
    r = post_text(service, secret, lone, content_type="application/octet-stream")
    assert r.status_code == 400 and "?format=" in r.json()["detail"]
    assert len(stored(service, did)) == 4


def nmea(sentence: str) -> str:
    """``$<sentence>*hh`` with its checksum (XOR of the characters between ``$`` and ``*``)."""
    checksum = 0
    for byte in sentence.encode("ascii"):
        checksum ^= byte
    return f"${sentence}*{checksum:02X}"


def _ddmm(value: float, width: int) -> str:
    degrees = int(abs(value))
    return f"{degrees:0{width}d}{(abs(value) - degrees) * 60:09.6f}"


def rmc(fix: Fix, status: str = "A") -> str:
    hemi = ("N" if fix.lat >= 0 else "S", "E" if fix.lon >= 0 else "W")
    return nmea(
        f"GPRMC,{fix.t:%H%M%S}.00,{status},{_ddmm(fix.lat, 2)},{hemi[0]},"
        f"{_ddmm(fix.lon, 3)},{hemi[1]},0.4,181.2,{fix.t:%d%m%y},,,A"
    )


def gga(fix: Fix, sats: int = 9, hdop: float = 0.9) -> str:
    return nmea(
        f"GPGGA,{fix.t:%H%M%S}.00,{_ddmm(fix.lat, 2)},N,{_ddmm(fix.lon, 3)},W,1,{sats:02d},"
        f"{hdop},2.3,M,-30.1,M,,"
    )


def test_nmea_mode_from_pdnav_or_the_request(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    fixes = track([0, 0, 2, 4, 6], "ddddd", seconds_ago(400))
    log = "\n".join([
        "# gps log of d-01",  # a comment first: still NMEA, by its sentences
        rmc(fixes[0]), gga(fixes[0]),  # before any $PDNAV: the request's mode, or none
        nmea("GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00"),
        nmea("PDNAV,actuate,41,3f9c2a7e"),
        gga(fixes[1]), rmc(fixes[1]),
        rmc(fixes[2])[:-2] + "00",  # a wrong checksum
        nmea("PDNAV,drift,42,"),
        rmc(fixes[3], status="V"),  # the receiver has no fix
        rmc(fixes[4]),
    ]) + "\n"  # fmt: skip

    r = post_text(service, secret, log)
    counts, reasons = text_reply(r)
    assert counts == (2, 0, 3)
    assert reasons[0].startswith("line 2: no controller mode")
    assert reasons[2].startswith("line 8: checksum") or "checksum" in reasons[2]
    assert reasons[3] == "line 10: no fix (RMC status V)"
    rows = stored(service, did)
    assert [(r["t"], r["mode"], r["seq_key"], r["policy_sha"], r["sats"], r["hdop"])
            for r in rows] == [(fixes[1].t, "actuate", 41, "3f9c2a7e", 9, 0.9),
                               (fixes[4].t, "drift", 42, None, None, None)]  # fmt: skip
    for row, fix in zip(rows, (fixes[1], fixes[4]), strict=True):
        assert (row["lat"], row["lon"]) == pytest.approx((fix.lat, fix.lon), abs=1e-9)
    assert {r["protocol"] for r in rows} == {"nmea"}

    # ?mode= labels the fixes before the first $PDNAV; the $PDNAV still wins after it.
    counts, reasons = text_reply(post_text(service, secret, log, format="nmea", mode="drift"))
    assert counts == (1, 2, 2) and set(reasons) == {2, 3}
    first = stored(service, did)[-1]
    assert (first["t"], first["mode"], first["seq_key"]) == (fixes[0].t, "drift", -1)
    r = post_text(service, secret, log, mode="swim")
    assert r.status_code == 422 and "mode" in r.text
    assert len(stored(service, did)) == 3


def test_osmand_query_form_and_traccar_json(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    service.client.headers.pop("Authorization", None)  # a phone sends no header
    t = seconds_ago(120)
    lon, lat = lonlat(0, 650)
    query = {"id": secret, "lat": f"{lat}", "lon": f"{lon}", "timestamp": int(t.timestamp()),
             "hdop": "1.5", "speed": "0.6", "batt": "87.0", "accuracy": "4.8"}  # fmt: skip
    r = service.client.get(f"{API}/telemetry/osmand", params=query)
    assert r.status_code == 200, r.text
    assert statuses(r.json()) == ["accepted"]
    r = service.client.get(f"{API}/telemetry/osmand", params=query)  # resent
    assert statuses(r.json()) == ["duplicate"]
    # Form-encoded POST (OsmAnd), a later fix, actuating, milliseconds timestamp.
    form = {**query, "timestamp": int(t.timestamp() * 1000) + 2000, "mode": "actuate"}
    r = service.client.post(f"{API}/telemetry/osmand", data=form)
    assert statuses(r.json()) == ["accepted"]
    invalid = {**query, "timestamp": int(t.timestamp()) + 4, "valid": "false"}
    r = service.client.get(f"{API}/telemetry/osmand", params=invalid)
    assert statuses(r.json()) == ["rejected"] and "invalid" in r.json()["results"][0]["reason"]

    # Traccar Client JSON: a batch of locations, one a mock location, one without coords.
    def location(seconds, **extra):
        return {"timestamp": (t + timedelta(seconds=seconds)).isoformat().replace("+00:00", "Z"),
                "coords": {"latitude": lat - 1e-5 * seconds, "longitude": lon, "accuracy": 4.8},
                "battery": {"level": 0.87, "is_charging": False}, **extra}  # fmt: skip

    body = {"device_id": secret,
            "location": [location(6), location(8, mock=True), {"timestamp": 1}, location(10)]}  # fmt: skip
    r = service.client.post(f"{API}/telemetry/osmand", json=body)
    assert statuses(r.json()) == ["accepted", "rejected", "rejected", "accepted"]
    assert "mock" in r.json()["results"][1]["reason"]
    assert "coords" in r.json()["results"][2]["reason"]

    rows = stored(service, did)
    assert [(r["t"] - t).total_seconds() for r in rows] == [0, 2, 6, 10]
    assert [r["mode"] for r in rows] == ["drift", "actuate", "drift", "drift"]
    assert (rows[0]["lat"], rows[0]["lon"], rows[0]["hdop"]) == (lat, lon, 1.5)
    assert rows[0]["battery_v"] is None  # batt is a percentage, not volts
    assert {r["protocol"] for r in rows} == {"osmand"} and {r["seq_key"] for r in rows} == {-1}

    # An id that is no drifter's secret, or no id at all, stores nothing.
    r = service.client.get(f"{API}/telemetry/osmand", params={**query, "id": drifter["name"]})
    assert r.status_code == 401 and "device id" in r.json()["detail"]
    r = service.client.get(f"{API}/telemetry/osmand", params={**query, "id": "dd_" + "x" * 43})
    assert r.status_code == 401
    no_id = {k: v for k, v in query.items() if k != "id"}
    r = service.client.get(f"{API}/telemetry/osmand", params=no_id)
    assert r.status_code == 400 and "names no device" in r.json()["detail"]
    assert len(stored(service, did)) == 4


def test_latest_position_is_by_fix_time_not_arrival(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    t0 = seconds_ago(900)
    newest = fix_at(0, 600, t0 + timedelta(seconds=60), "actuate", seq=30, battery_v=12.2)
    older = [fix_at(0, 700 - k, t0 + timedelta(seconds=2 * k), seq=k, battery_v=12.6)
             for k in range(5)]  # fmt: skip
    assert statuses(post_json(service, secret, [as_json(newest)]).json()) == ["accepted"]
    assert (
        statuses(post_json(service, secret, [as_json(f) for f in older]).json()) == ["accepted"] * 5
    )
    fixes = fixes_of(service, did, secret)
    assert fixes[-1]["t"] == newest.t.isoformat() and fixes[-1]["seq"] == 30
    (summary,) = service.as_("viewer").get(f"{API}/fleet").json()
    assert summary["last_fix"]["t"] == newest.t.isoformat()
    assert (summary["mode"], summary["battery_v"], summary["fixes"]) == ("actuate", 12.2, 6)
    # since= and limit= window the list, still in fix-time order.
    since = (t0 + timedelta(seconds=4)).isoformat()
    r = service.client.get(
        f"{API}/drifters/{did}/fixes", params={"since": since, "limit": 2}, headers=device(secret)
    )
    assert [f["seq"] for f in r.json()] == [2, 3]


# -- hostile input ----------------------------------------------------------------------


def hostile_cases(valid: Fix) -> list[tuple[str, dict]]:
    """(name, request kwargs) of bodies an attacker or a broken link might send."""
    good = as_json(valid)
    line = encode_line(valid)
    lone_surrogate = json.dumps(good)[:-1] + ', "mode": "\\ud800"}'  # the later "mode" wins
    unicode_junk = (
        json.dumps([{**good, "mode": "dr\u0131ft"}, {**good, "mode": "\u202edrift"},
                    {**good, "policy_sha": "\u0663" * 8}])[:-1] + f", {lone_surrogate}]"
    ).encode()  # fmt: skip
    cases = [
        ("json NaN", {"content": json.dumps([{**good, "lat": float("nan")}]).encode()}),
        ("json Infinity", {"content": json.dumps([{**good, "lon": float("-inf")}]).encode()}),
        (
            "json 1e400",
            {"content": b'[{"t": 1780000000, "lat": 1e400, "lon": 0, "mode": "drift"}]'},
        ),
        ("json 1970", {"json": [{**good, "t": 0}, {**good, "t": "1970-01-01T00:00:00Z"}]}),
        ("json 2100", {"json": [{**good, "t": "2100-01-01T00:00:00Z"}, {**good, "t": 4102444800}]}),
        ("json (0, 0)", {"json": [{**good, "lat": 0, "lon": 0}]}),
        ("json strings", {"json": [{**good, "lat": "38.2"}, {**good, "t": "now"}]}),
        ("json sql mode", {"json": [{**good, "mode": "drift'); DROP TABLE fixes; --"}]}),
        ("json sql sha", {"json": [{**good, "policy_sha": "' OR 1=1 --"}]}),
        ("json seq", {"json": [{**good, "seq": -1}, {**good, "seq": 2**63}, {**good, "seq": "1"}]}),
        (
            "json extras",
            {"json": [{**good, "battery_v": 1e6}, {**good, "sats": 1.5}, {**good, "hdop": -1}]},
        ),
        ("json unicode", {"content": unicode_junk}),
        ("json elements", {"json": [None, 5, "x", [], {}]}),
        ("json not utf-8", {"content": b'[{"t": "\xff\xfe"}]'}),
        ("json truncated", {"content": json.dumps([good]).encode()[:-7]}),
        ("json deep", {"content": b"[" * 100_000}),
        ("json wrong shape", {"json": {"fix": good}}),
        ("json scalar", {"json": 42}),
        (
            "lines junk",
            {
                "content": f"{line[:20]}\n\x00\x01\x02\n\u00e9\u00e8\n{line}\u2603\n".encode(),
                "headers": {"Content-Type": "text/plain"},
            },
        ),
        (
            "lines sql",
            {
                "content": b"DN1,'; DROP TABLE fixes; --*ABCD\n",
                "headers": {"Content-Type": "text/plain"},
            },
        ),
        (
            "lines long",
            {"content": b"DN1," + b"9" * 600 + b"\n", "headers": {"Content-Type": "text/plain"}},
        ),
        ("lines binary", {"content": bytes(range(256)) * 4, "params": {"format": "lines"}}),
        (
            "nmea junk",
            {
                "content": b"$GPRMC,\xff\xff*00\n$\n$$$$\n$GPRMC*\n!AIVDM,1,1,,A,x*00\n",
                "headers": {"Content-Type": "text/plain"},
            },
        ),
        (
            "nmea 1980",
            {
                "content": (
                    rmc(dataclasses.replace(valid, t=datetime(1985, 1, 1, tzinfo=UTC))) + "\n"
                ).encode(),
                "params": {"format": "nmea", "mode": "drift"},
            },
        ),
        ("format", {"json": [good], "params": {"format": "xml"}}),
    ]
    return cases


def test_hostile_input_is_refused_and_never_stored(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    valid = fix_at(0, 700, seconds_ago(60), seq=1)
    accepted = 0
    for name, kwargs in hostile_cases(valid):
        headers = {**device(secret), **kwargs.pop("headers", {})}
        r = service.client.post(f"{API}/telemetry", headers=headers, **kwargs)
        assert r.status_code in (200, 400, 422), (name, r.status_code, r.text)
        if r.status_code != 200:
            assert r.json()["detail"], name
        elif r.headers["content-type"].startswith("text/plain"):
            (a, _, rejected), reasons = text_reply(r)
            accepted += a
            assert a == 0 and rejected == len(reasons) > 0, (name, r.text)
        else:
            reply = r.json()
            assert reply["accepted"] == 0 and reply["rejected"] >= 1, (name, reply)
            assert all(x["reason"] for x in reply["results"] if x["status"] == "rejected")
    # OsmAnd: junk in every parameter.
    service.client.headers.pop("Authorization", None)
    lon, lat = lonlat(0, 700)
    base = {"id": secret, "lat": lat, "lon": lon, "timestamp": int(valid.t.timestamp())}
    for bad in ({"lat": "nan"}, {"lon": "inf"}, {"lat": "0x1A"}, {"lat": "３８"},
                {"timestamp": "0"}, {"timestamp": "4102444800"}, {"timestamp": "yesterday"},
                {"lat": "1' OR '1'='1"}, {"mode": "🚀"}, {"hdop": "-1"}):  # fmt: skip
        r = service.client.get(f"{API}/telemetry/osmand", params={**base, **bad})
        assert r.status_code == 200, (bad, r.text)
        assert statuses(r.json()) == ["rejected"], bad
    for bad_id in ("", "x" * 65, "a\x00b", "'; DROP TABLE drifters; --"):
        r = service.client.get(f"{API}/telemetry/osmand", params={**base, "id": bad_id})
        assert r.status_code in (400, 401), (bad_id, r.text)
    for body in (b"{", b'{"device_id": 5, "location": {}}', b"\xff=\xfe", b"[1, 2]", b"lat=nan"):
        r = service.client.post(f"{API}/telemetry/osmand", params={"id": secret}, content=body)
        assert r.status_code in (200, 400), (body, r.text)
        assert r.status_code == 400 or statuses(r.json()) == ["rejected"], (body, r.text)

    assert accepted == 0 and stored(service) == []
    # The tables the SQL-ish strings named are intact, and a valid fix still goes in.
    with service.client.app.state.runtime.sessions() as s:
        assert s.scalar(select(func.count()).select_from(Drifter)) == 1
    assert statuses(post_json(service, secret, [as_json(valid)]).json()) == ["accepted"]
    (row,) = stored(service, did)
    assert isinstance(check_fix(valid, datetime.now(UTC)), Fix)
    assert content([row]) == [row_of(valid)]


def test_body_and_batch_limits(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    limit = service.settings.max_body_bytes
    t0 = seconds_ago(3 * MAX_FIXES_PER_REQUEST)
    many = [
        fix_at(0, 700, t0 + timedelta(seconds=k), seq=k) for k in range(MAX_FIXES_PER_REQUEST + 1)
    ]
    line = encode_line(many[0]) + "\n"
    big = (line * (limit // len(line) + 1)).encode()
    assert len(big) > limit
    r = post_text(service, secret, big)
    assert r.status_code == 413 and f"{limit:,} bytes" in r.json()["detail"]
    # Streamed without a Content-Length: still refused while it arrives.
    chunks = [big[i : i + 65536] for i in range(0, len(big), 65536)]
    r = service.client.post(
        f"{API}/telemetry", content=iter(chunks),
        headers={**device(secret), "Content-Type": "text/plain"},
    )  # fmt: skip
    assert r.status_code == 413
    assert stored(service, did) == []

    # 10,001 fixes fit in the body limit but not in one request.
    r = post_text(service, secret, as_lines(many))
    assert r.status_code == 400 and f"more than {MAX_FIXES_PER_REQUEST}" in r.json()["detail"]
    r = post_json(service, secret, [as_json(f) for f in many])
    assert r.status_code == 400 and f"more than {MAX_FIXES_PER_REQUEST}" in r.json()["detail"]
    assert stored(service, did) == []
    # Exactly the limit goes in, over many INSERT chunks; resent, all are duplicates.
    assert MAX_FIXES_PER_REQUEST > 4 * INSERT_CHUNK
    body = as_lines(many[:MAX_FIXES_PER_REQUEST])
    assert text_reply(post_text(service, secret, body)) == ((MAX_FIXES_PER_REQUEST, 0, 0), {})
    assert text_reply(post_text(service, secret, body)) == ((0, MAX_FIXES_PER_REQUEST, 0), {})
    assert [r["seq_key"] for r in stored(service, did)] == list(range(MAX_FIXES_PER_REQUEST))


# -- database failures ------------------------------------------------------------------


@contextmanager
def other_connection(service):
    """A connection of another process's kind (its own engine), in autocommit."""
    engine = create_engine(service.settings.url, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as connection:
            yield connection
    finally:
        engine.dispose()


@contextmanager
def fixes_table_away(service):
    """The fixes table renamed by another connection (as a botched migration would), then
    put back."""
    with other_connection(service) as c:
        c.execute(text("ALTER TABLE fixes RENAME TO fixes_away"))
        try:
            yield
        finally:
            c.execute(text("ALTER TABLE fixes_away RENAME TO fixes"))


@contextmanager
def insert_fails_at_seq(service, seq: int):
    """The database refuses to insert the fix with ``seq`` (a trigger raising, as a full disk
    or a constraint of a newer schema would), so a request fails after some rows went in."""
    with other_connection(service) as c:
        if c.dialect.name == "sqlite":
            c.execute(text(
                "CREATE TRIGGER refuse BEFORE INSERT ON fixes "
                f"WHEN NEW.seq_key = {seq} BEGIN SELECT RAISE(ABORT, 'disk I/O error'); END"
            ))  # fmt: skip
        else:
            c.execute(text(
                "CREATE FUNCTION refuse() RETURNS trigger LANGUAGE plpgsql AS $$ BEGIN "
                f"IF NEW.seq_key = {seq} THEN RAISE EXCEPTION 'disk I/O error'; END IF; "
                "RETURN NEW; END $$"
            ))  # fmt: skip
            c.execute(text(
                "CREATE TRIGGER refuse BEFORE INSERT ON fixes FOR EACH ROW EXECUTE FUNCTION refuse()"
            ))  # fmt: skip
        try:
            yield
        finally:
            c.execute(
                text("DROP TRIGGER refuse" + ("" if c.dialect.name == "sqlite" else " ON fixes"))
            )
            if c.dialect.name != "sqlite":
                c.execute(text("DROP FUNCTION refuse()"))


@contextmanager
def postgres_refusing_connections(service):
    """The server drops the service's connections and refuses new ones (a restart or a full
    connection table), then takes them again."""
    name = make_url(service.settings.url).database
    with other_connection(service) as own:
        own.execute(text(f'ALTER DATABASE "{name}" CONNECTION LIMIT 0'))
    server = make_url(service.settings.url).set(database="postgres")
    engine = create_engine(server, isolation_level="AUTOCOMMIT")
    try:
        with engine.connect() as c:
            c.execute(
                text("SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = :n"),
                {"n": name},
            )
            yield
            c.execute(text(f'ALTER DATABASE "{name}" CONNECTION LIMIT -1'))
    finally:
        engine.dispose()


def assert_unavailable(response) -> None:
    assert response.status_code == 503, response.text
    assert int(response.headers["Retry-After"]) > 0
    assert "nothing was stored" in response.json()["detail"]


def test_database_failure_rejects_the_request_and_loses_nothing(service, caplog):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    fixes = track([0] * 1000, "d" * 1000, seconds_ago(3000))
    first, second = fixes[:10], fixes[10:20]
    acknowledged = [row_of(f) for f in first]
    assert (
        statuses(post_json(service, secret, [as_json(f) for f in first]).json())
        == ["accepted"] * 10
    )

    # The table is gone: every format answers 503 and nothing is acknowledged.
    overlap = first[5:] + second
    with fixes_table_away(service):
        assert_unavailable(post_json(service, secret, [as_json(f) for f in overlap]))
        assert_unavailable(post_text(service, secret, as_lines(overlap)))
        lon, lat = lonlat(5, 5)
        query = {
            "id": secret,
            "lat": lat,
            "lon": lon,
            "timestamp": int(second[0].t.timestamp()) + 1,
        }
        service.client.headers.pop("Authorization", None)
        assert_unavailable(service.client.get(f"{API}/telemetry/osmand", params=query))
    assert content(stored(service, did)) == acknowledged
    # Recovered, the resend is taken: what was acknowledged before shows as duplicate.
    assert text_reply(post_text(service, secret, as_lines(overlap))) == ((10, 5, 0), {})
    acknowledged += [row_of(f) for f in second]
    assert content(stored(service, did)) == acknowledged

    # The database fails on the second INSERT chunk: the first chunk is not kept either.
    rest = fixes[20:]
    assert len(rest) > INSERT_CHUNK
    caplog.clear()
    with insert_fails_at_seq(service, rest[INSERT_CHUNK + 10].seq), caplog.at_level("ERROR"):
        assert_unavailable(post_text(service, secret, as_lines(rest)))
        assert content(stored(service, did)) == acknowledged
    # Not an outage: the device resends, and the operator is told with the database's error.
    (refused,) = [r for r in caplog.records if r.name == "app.api.routes.telemetry"]
    assert refused.exc_info and "disk I/O error" in str(refused.exc_info[1])
    assert text_reply(post_text(service, secret, as_lines(rest))) == ((len(rest), 0, 0), {})
    acknowledged += [row_of(f) for f in rest]
    assert content(stored(service, did)) == acknowledged

    if service.settings.url.startswith("postgresql"):
        later = fix_at(0, 10, fixes[-1].t + timedelta(seconds=2), seq=5000)
        with postgres_refusing_connections(service):
            assert_unavailable(post_json(service, secret, [as_json(later)]))
        # The pool's dead connections are replaced; the resend goes in.
        assert statuses(post_json(service, secret, [as_json(later)]).json()) == ["accepted"]
        acknowledged.append(row_of(later))
    assert content(stored(service, did)) == acknowledged


# -- order independence -----------------------------------------------------------------


def base_fixes(start: datetime, served: str) -> list[Fix]:
    """One drifter's day: a rescue from danger (one fix with a foreign policy hash), a
    beaching, and two drift runs split by a gap (velocities)."""
    rescue = track([0, 0, 16, 36, 36, 30, 15, 4, 0, 0], "dddaaaaddd", start,
                   policy_sha=served[:8])  # fmt: skip
    rescue[1] = dataclasses.replace(rescue[1], policy_sha="deadbeef")
    beaching = [
        dataclasses.replace(f, seq=100 + f.seq)
        for f in track([0, 0, 30, 44, 50, 56, 58, 50, 56], "dddaaaaaa", start + timedelta(seconds=300), y0=600)
    ]  # fmt: skip
    times = [600 + 2 * k for k in range(8)] + [800 + 2 * k for k in range(8)]
    drifting = [
        fix_at(
            0.3 * s / 2, 400 - 0.6 * s, start + timedelta(seconds=s), seq=200 + k, battery_v=12.5
        )
        for k, s in enumerate(times)
    ]
    return rescue + beaching + drifting


def derived(service, drifter: dict) -> dict:
    """Everything computed from a drifter's fixes, as the API gives it to anyone."""
    did, headers = drifter["id"], device(drifter["token"])
    out = {"fixes": fixes_of(service, did, drifter["token"])}
    out["segments"] = service.client.get(f"{API}/drifters/{did}/segments", headers=headers).json()
    csv = service.client.get(f"{API}/drifters/{did}/velocities.csv", headers=headers)
    assert csv.status_code == 200
    out["csv"] = csv.content
    out["events"] = [
        (e["kind"], e["t"], e["detail"]) for e in reversed(events(service, drifter_id=did))
    ]
    out["rows"] = sorted(content(stored(service, did)), key=lambda r: (r["t"], r["seq_key"]))
    return out


def test_permutations_and_duplicates_of_batches_give_the_same_results(service_factory):
    service = service_factory(stale_after_s=86400.0)  # not stale: 'age_s' would differ by run
    mission = create_channel_mission(service.as_("planner"))
    solve(service, mission["id"])
    reference = register(service, mission["id"], "ref")
    fixes = base_fixes(seconds_ago(1800), served_sha(service, reference))
    cuts = [(0, 8), (6, 15), (15, 22), (22, 30), (28, len(fixes))]
    batches = [("json" if k % 2 == 0 else "lines", fixes[a:b]) for k, (a, b) in enumerate(cuts)]
    batches.append(("lines", [fixes[3], fixes[17], fixes[29]]))

    def post_all(drifter, plan):
        for kind, batch in plan:
            if kind == "json":
                r = post_json(service, drifter["token"], [as_json(f) for f in batch])
                assert r.status_code == 200 and r.json()["rejected"] == 0, r.text
            else:
                assert text_reply(post_text(service, drifter["token"], as_lines(batch)))[0][2] == 0

    post_all(reference, batches)
    shuffled = []
    for seed in range(5):
        rng = random.Random(seed)
        plan = [(kind, rng.sample(batch, len(batch))) for kind, batch in batches]
        plan += rng.choices(plan, k=3)  # resent batches
        rng.shuffle(plan)
        assert plan != batches
        drifter = register(service, mission["id"], f"p{seed}")
        post_all(drifter, plan)
        shuffled.append(drifter)
    derive(service)

    expected = derived(service, reference)
    assert len(expected["rows"]) == len(fixes)
    assert {"danger", "target", "beached", "policy_mismatch"} <= {e[0] for e in expected["events"]}
    assert len(expected["segments"]) >= 4 and expected["csv"].count(b"\n") >= 10
    for drifter in shuffled:
        got = derived(service, drifter)
        for key in expected:
            assert got[key] == expected[key], (drifter["name"], key)


# -- exports ----------------------------------------------------------------------------


def test_velocity_exports_and_the_trajectory_netcdf(service):
    _, drifter = mission_with_drifter(service)
    did, secret = drifter["id"], drifter["token"]
    headers = device(secret)
    for ext in ("csv", "geojson", "nc"):
        r = service.client.get(f"{API}/drifters/{did}/velocities.{ext}", headers=headers)
        assert r.status_code == 404 and "no fixes" in r.json()["detail"], ext
    r = service.client.get(f"{API}/drifters/{did}/velocities.xml", headers=headers)
    assert r.status_code == 422
    # Drift at a steady 0.6 m/s south with one actuated stretch in the middle.
    start = seconds_ago(900)
    modes = "d" * 8 + "aaa" + "d" * 8
    fixes = [fix_at(0, 900 - 1.2 * k, start + timedelta(seconds=2 * k),
                    "actuate" if m == "a" else "drift", seq=k) for k, m in enumerate(modes)]  # fmt: skip
    assert post_json(service, secret, [as_json(f) for f in fixes]).json()["accepted"] == len(fixes)

    csv = service.client.get(f"{API}/drifters/{did}/velocities.csv", headers=headers)
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    header, *rows = csv.text.strip().split("\n")
    assert header == "time,lat,lon,u,v,u_true,v_true,segment,fix_index"
    # Interior drift fixes only, none next to the actuation: 1–5 and 13–17.
    assert [int(r.split(",")[-1]) for r in rows] == [*range(1, 6), *range(13, 18)]
    v_north = [float(r.split(",")[6]) for r in rows]
    assert v_north == pytest.approx([-0.6] * 10, abs=0.02)  # microdegree rounding: ±0.1 m

    geojson = service.client.get(f"{API}/drifters/{did}/velocities.geojson", headers=headers)
    assert geojson.headers["content-type"] == "application/geo+json"
    collection = geojson.json()
    assert collection["type"] == "FeatureCollection" and len(collection["features"]) == 10
    assert collection["features"][0]["geometry"]["type"] == "Point"

    nc = service.client.get(f"{API}/drifters/{did}/velocities.nc", headers=headers)
    assert nc.status_code == 200 and nc.headers["content-type"] == "application/x-netcdf"
    with xr.open_dataset(io.BytesIO(nc.content)) as ds:
        assert ds.attrs["featureType"] == "trajectory"
        assert ds.attrs["Conventions"].startswith("CF-1.6")
        assert ds.sizes["obs"] == len(fixes)
        assert ds["trajectory"].attrs["cf_role"] == "trajectory_id"
        assert str(ds["trajectory"].values) == "d-01"
        north = ds["northward_sea_water_velocity"].values
        assert np.isnan(north).sum() == len(fixes) - 10
        assert north[~np.isnan(north)] == pytest.approx(v_north, abs=1e-12)
        assert list(ds["lat"].values) == [f.lat for f in fixes]
