"""Helpers for the telemetry API tests (tests/web): fixes on the channel mission in every
format a drifter sends, posting them with a device secret, registering drifters, reading back
what was stored, solving, deriving events, and signed requests."""

import hashlib
import hmac
import time
from datetime import UTC, datetime, timedelta

import numpy as np
from sqlalchemy import select

from app.core.fixes import Fix
from app.core.grid import xy_to_lonlat
from app.db.models import TelemetryFix
from app.telemetry import encode_line
from tests.support.missions import ORIGIN
from tests.support.webtools import create_channel_mission, wait_for_jobs

API = "/api/v1"
EPSG = 32610  # the channel's UTM zone (10N)
COLUMNS = ("t", "seq_key", "lat", "lon", "mode", "policy_sha", "battery_v", "hdop", "sats")


def seconds_ago(seconds: float) -> datetime:
    """A fix time ``seconds`` before now, on a whole second (so every format carries it)."""
    return datetime.now(UTC).replace(microsecond=0) - timedelta(seconds=seconds)


def lonlat(x: float, y: float) -> tuple[float, float]:
    """Lon/lat of channel-local metres (from ``missions.ORIGIN``), to the microdegree, so the
    JSON and DN1 forms of a fix are the same fix."""
    lon, lat = xy_to_lonlat(np.array(ORIGIN[0] + x), np.array(ORIGIN[1] + y), EPSG)
    return round(float(lon), 6), round(float(lat), 6)


def fix_at(x: float, y: float, t: datetime, mode: str = "drift", **extra) -> Fix:
    lon, lat = lonlat(x, y)
    return Fix(t=t, lat=lat, lon=lon, mode=mode, **extra)


def as_json(fix: Fix) -> dict:
    """A JSON batch element; optional fields only when set."""
    out = {"t": fix.t.isoformat(), "lat": fix.lat, "lon": fix.lon, "mode": fix.mode}
    for name in ("seq", "policy_sha", "battery_v", "hdop", "sats"):
        if getattr(fix, name) is not None:
            out[name] = getattr(fix, name)
    return out


def as_lines(fixes) -> str:
    return "".join(encode_line(f) + "\n" for f in fixes)


def track(xs, modes, start: datetime, y0: float = 700.0, **extra) -> list[Fix]:
    """Fixes every 2 s drifting south 1.2 m a fix at the given x (m across the channel);
    ``modes`` is a string of ``d``/``a``; ``seq`` counts from 0."""
    return [
        fix_at(x, y0 - 1.2 * k, start + timedelta(seconds=2 * k),
               "actuate" if m == "a" else "drift", seq=k, **extra)
        for k, (x, m) in enumerate(zip(xs, modes, strict=True))
    ]  # fmt: skip


def device(secret: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {secret}"}


def register(service, mission_id: int, name: str, path_choice: str = "only") -> dict:
    """A registered drifter's JSON, with its device secret in ``token``."""
    r = service.as_("planner").post(
        f"{API}/drifters", json={"name": name, "mission_id": mission_id, "path_choice": path_choice}
    )
    assert r.status_code == 201, r.text
    return r.json()


def post_json(service, secret: str, items, **params):
    return service.client.post(
        f"{API}/telemetry", json=items, params=params, headers=device(secret)
    )


def post_text(service, secret: str, body: str | bytes, content_type="text/plain", **params):
    data = body.encode() if isinstance(body, str) else body
    headers = {**device(secret), "Content-Type": content_type}
    return service.client.post(f"{API}/telemetry", content=data, params=params, headers=headers)


def text_reply(response) -> tuple[tuple[int, int, int], dict[int, str]]:
    """``OK a d r`` and the ``index reason`` lines of a text-format answer."""
    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("text/plain")
    assert response.text.endswith("\n")
    head, *rest = response.text.rstrip("\n").split("\n")
    word, *counts = head.split(" ")
    assert word == "OK" and len(counts) == 3, head
    reasons = {}
    for line in rest:
        index, reason = line.split(" ", 1)
        reasons[int(index)] = reason
    return tuple(int(c) for c in counts), reasons


def statuses(reply: dict) -> list[str]:
    assert [r["index"] for r in reply["results"]] == list(range(len(reply["results"])))
    assert {k: reply[k] for k in ("accepted", "duplicate", "rejected")} == {
        s: sum(r["status"] == s for r in reply["results"]) for s in ("accepted", "duplicate", "rejected")
    }  # fmt: skip
    return [r["status"] for r in reply["results"]]


def stored(service, drifter_id: int | None = None) -> list[dict]:
    """The stored fix rows (all drifters when None), as dicts of ``COLUMNS`` and protocol."""
    query = select(TelemetryFix).order_by(TelemetryFix.id)
    if drifter_id is not None:
        query = query.where(TelemetryFix.drifter_id == drifter_id)
    with service.client.app.state.runtime.sessions() as s:
        return [
            {c: getattr(row, c) for c in (*COLUMNS, "protocol", "drifter_id", "received_at")}
            for row in s.scalars(query)
        ]


def row_of(fix: Fix) -> dict:
    return {c: getattr(fix, c) for c in COLUMNS if c != "seq_key"} | {
        "seq_key": -1 if fix.seq is None else fix.seq
    }


def content(rows) -> list[dict]:
    """Rows without what depends on arrival (protocol, drifter, time received)."""
    return [{c: r[c] for c in COLUMNS} for r in rows]


def fixes_of(service, drifter_id: int, secret: str) -> list[dict]:
    r = service.client.get(f"{API}/drifters/{drifter_id}/fixes", headers=device(secret))
    assert r.status_code == 200, r.text
    return r.json()


def mission_with_drifter(service, name: str = "d-01") -> tuple[dict, dict]:
    mission = create_channel_mission(service.as_("planner"))
    return mission, register(service, mission["id"], name)


def solve(service, mission_id: int, **body) -> list[dict]:
    client = service.as_("planner")
    r = client.post(f"{API}/missions/{mission_id}/solves", json=body)
    assert r.status_code == 202, r.text
    jobs = wait_for_jobs(client, [j["id"] for j in r.json()["jobs"]])
    assert all(j["status"] == "successful" for j in jobs), jobs
    return jobs


def served_sha(service, drifter: dict) -> str:
    r = service.client.get(
        f"{API}/drifters/{drifter['id']}/manifest", headers=device(drifter["token"])
    )
    assert r.status_code == 200, r.text
    (entry,) = r.json()["policies"]
    return entry["sha256"]


def derive(service) -> None:
    """Derive every drifter's events now, as the background deriver does."""
    service.client.app.state.runtime.deriver.run_once(sweep=True)


def events(service, **params) -> list[dict]:
    r = service.as_("viewer").get(f"{API}/events", params=params)
    assert r.status_code == 200, r.text
    return r.json()


def signed(secret: str, name: str, method: str, target: str, body: bytes, *, at=None, key=None):
    """Headers signing a request for ``target`` (path and query as sent) with ``body``; the key
    is the hex SHA-256 of the secret unless ``key`` is given."""
    timestamp = str(int(time.time() if at is None else at))
    key = hashlib.sha256(secret.encode()).hexdigest().encode() if key is None else key
    message = "\n".join([timestamp, method, target, hashlib.sha256(body).hexdigest()])
    signature = hmac.new(key, message.encode(), hashlib.sha256).hexdigest()
    return {
        "X-Driftnav-Drifter": name,
        "X-Driftnav-Timestamp": timestamp,
        "X-Driftnav-Signature": signature,
    }


def two_drifters(service, **solved) -> tuple[dict, dict, dict]:
    """The channel mission with path choices 'only' and 'alt', drifters 'a' (only) and 'b'
    (alt)."""
    client = service.as_("planner")
    mission = create_channel_mission(client)
    choice = {"name": "alt", "shore": ["R1"], "center": ["C"]}
    assert (
        client.post(f"{API}/missions/{mission['id']}/path-choices", json=choice).status_code == 201
    )
    if solved:
        solve(service, mission["id"])
    a = register(service, mission["id"], "a", "only")
    b = register(service, mission["id"], "b", "alt")
    return mission, a, b
