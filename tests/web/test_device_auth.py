"""Device identity (issue 5, item 1) through the API, on SQLite and PostgreSQL.

A drifter's secret identifies it: it posts fixes for itself only, reads its own manifest,
fixes, exports and policy files and nothing of another drifter, and opens no operator route.
Rotating the secret retires the old one at once. Signed requests (HMAC-SHA256 over the
timestamp, method, path with query and body hash, keyed by the SHA-256 of the secret) are
computed by tests/support/telemetry.py from the recipe in docs/telemetry-protocol.md, not with
the server's code.
"""

import hashlib
import time
from datetime import timedelta

from tests.support.telemetry import (
    API,
    as_json,
    as_lines,
    device,
    fix_at,
    fixes_of,
    lonlat,
    post_json,
    post_text,
    seconds_ago,
    signed,
    statuses,
    stored,
    text_reply,
    track,
    two_drifters,
)

WINDOW_S = 300


def anonymous(service):
    """The test client without an operator token."""
    service.client.headers.pop("Authorization", None)
    return service.client


def test_a_device_posts_only_its_own_fixes(service):
    _, a, b = two_drifters(service)
    fixes = track([0, 0, 2], "dda", seconds_ago(600))
    assert (
        statuses(post_json(service, a["token"], [as_json(f) for f in fixes]).json())
        == ["accepted"] * 3
    )
    assert text_reply(post_text(service, b["token"], as_lines(fixes[:1]))) == ((1, 0, 0), {})
    # The same fix under the other drifter is that drifter's: each secret picked its drifter.
    assert [r["seq_key"] for r in stored(service, a["id"])] == [0, 1, 2]
    assert [r["seq_key"] for r in stored(service, b["id"])] == [0]

    # OsmAnd with a bearer secret: the id must be the authenticated drifter's own name.
    lon, lat = lonlat(0, 500)
    query = {"lat": lat, "lon": lon, "timestamp": int(seconds_ago(30).timestamp())}
    client = anonymous(service)
    for other_id in (b["name"], b["token"]):
        r = client.get(
            f"{API}/telemetry/osmand", params={**query, "id": other_id}, headers=device(a["token"])
        )
        assert r.status_code == 403 and "is not this drifter" in r.json()["detail"]
    r = client.get(
        f"{API}/telemetry/osmand", params={**query, "id": "a"}, headers=device(a["token"])
    )
    assert statuses(r.json()) == ["accepted"]
    assert len(stored(service, a["id"])) == 4 and len(stored(service, b["id"])) == 1

    # Operator tokens, other schemes and garbage are no device.
    body = [as_json(fix_at(0, 100, seconds_ago(10)))]
    for role in ("viewer", "planner", "admin"):
        r = client.post(f"{API}/telemetry", json=body, headers=service.auth(role))
        assert r.status_code == 401, role
    for authorization in (None, "Basic YTpi", "Bearer ", "Bearer dd_nope", f"Bearer {a['token']}x",
                          f"Bearer {hashlib.sha256(a['token'].encode()).hexdigest()}"):  # fmt: skip
        headers = {} if authorization is None else {"Authorization": authorization}
        r = client.post(f"{API}/telemetry", json=body, headers=headers)
        assert r.status_code == 401 and r.headers["WWW-Authenticate"] == "Bearer", authorization
        r = client.get(f"{API}/telemetry/osmand", params={**query, "id": "a"}, headers=headers)
        assert r.status_code == 401, authorization
    assert len(stored(service)) == 5


def test_a_device_reads_only_its_own_data(service):
    mission, a, b = two_drifters(service, solved=True)
    post_json(service, a["token"], [as_json(f) for f in track([0, 0, 0], "ddd", seconds_ago(300))])
    post_json(service, b["token"], [as_json(f) for f in track([0, 0, 0], "ddd", seconds_ago(300))])
    client = anonymous(service)
    mine = device(a["token"])
    manifest = client.get(f"{API}/drifters/{a['id']}/manifest", headers=mine)
    assert manifest.status_code == 200 and manifest.json()["drifter"] == "a"
    (entry,) = manifest.json()["policies"]
    assert client.get(entry["url"], headers=mine).status_code == 200
    assert len(fixes_of(service, a["id"], a["token"])) == 3
    for route in ("segments", "velocities.csv", "velocities.geojson", "velocities.nc"):
        assert client.get(f"{API}/drifters/{a['id']}/{route}", headers=mine).status_code == 200

    # Another drifter's data, or one that does not exist, is forbidden alike.
    (others,) = client.get(f"{API}/drifters/{b['id']}/manifest", headers=device(b["token"])).json()[
        "policies"
    ]
    assert others["policy_id"] != entry["policy_id"]
    assert client.get(others["url"], headers=mine).status_code == 403
    for drifter_id in (b["id"], 9999):
        for route in ("manifest", "fixes", "segments", "velocities.csv", "velocities.nc"):
            r = client.get(f"{API}/drifters/{drifter_id}/{route}", headers=mine)
            assert r.status_code == 403, (drifter_id, route, r.text)
            assert "own" in r.json()["detail"]

    # Operator routes do not know device secrets at all.
    base = f"{API}/missions/{mission['id']}"
    for method, url in [
        ("GET", f"{API}/missions"), ("GET", base), ("GET", f"{API}/drifters"),
        ("GET", f"{API}/drifters/{a['id']}"), ("GET", f"{API}/fleet"), ("GET", f"{API}/events"),
        ("GET", f"{API}/stream"), ("GET", f"{API}/jobs"), ("GET", f"{base}/policies"),
        ("GET", f"{API}/policies/{entry['policy_id']}"), ("POST", f"{API}/drifters/{a['id']}/token"),
        ("PATCH", f"{API}/drifters/{a['id']}"), ("DELETE", f"{API}/drifters/{a['id']}"),
        ("POST", f"{API}/events/1/acknowledge"), ("POST", f"{base}/solves"), ("GET", f"{API}/tokens"),
    ]:  # fmt: skip
        r = client.request(method, url, headers=mine, json={} if method != "GET" else None)
        assert r.status_code == 401, (method, url, r.status_code, r.text)
    assert (
        client.get(f"{API}/drifters/{a['id']}", headers=service.auth("viewer")).status_code == 200
    )


def test_a_rotated_secret_stops_working_at_once(service):
    _, a, _ = two_drifters(service)
    old = a["token"]
    assert statuses(
        post_json(service, old, [as_json(fix_at(0, 900, seconds_ago(100)))]).json()
    ) == ["accepted"]
    assert (
        anonymous(service)
        .post(f"{API}/drifters/{a['id']}/token", headers=service.auth("viewer"))
        .status_code
        == 403
    )
    r = service.client.post(f"{API}/drifters/{a['id']}/token", headers=service.auth("planner"))
    assert r.status_code == 200
    new = r.json()["token"]
    assert new != old and new.startswith("dd_")

    client = anonymous(service)
    fix = [as_json(fix_at(0, 890, seconds_ago(90)))]
    lon, lat = lonlat(0, 880)
    query = {"lat": lat, "lon": lon, "timestamp": int(seconds_ago(80).timestamp())}
    body = b'[{"t": 1, "lat": 1, "lon": 1, "mode": "drift"}]'
    assert post_json(service, old, fix).status_code == 401
    assert client.get(f"{API}/drifters/{a['id']}/manifest", headers=device(old)).status_code == 401
    assert client.get(f"{API}/drifters/{a['id']}/fixes", headers=device(old)).status_code == 401
    assert client.get(f"{API}/telemetry/osmand", params={**query, "id": old}).status_code == 401
    headers = signed(old, "a", "POST", f"{API}/telemetry", body)
    assert client.post(f"{API}/telemetry", content=body, headers=headers).status_code == 401
    assert len(stored(service, a["id"])) == 1

    assert statuses(post_json(service, new, fix).json()) == ["accepted"]
    assert statuses(client.get(f"{API}/telemetry/osmand", params={**query, "id": new}).json()) == [
        "accepted"
    ]
    assert client.get(f"{API}/drifters/{a['id']}/manifest", headers=device(new)).status_code == 200
    assert len(stored(service, a["id"])) == 3


def test_signed_requests(service):
    _, a, b = two_drifters(service)
    client = anonymous(service)
    url = f"{API}/telemetry"
    fixes = track([0, 0, 2, 4], "ddaa", seconds_ago(400))
    body = as_lines(fixes).encode()
    text = {"Content-Type": "text/plain"}

    headers = signed(a["token"], "a", "POST", url, body)
    r = client.post(url, content=body, headers={**text, **headers})
    assert text_reply(r) == ((4, 0, 0), {})
    # The same signed request again, inside the window (a replay): nothing new.
    r = client.post(url, content=body, headers={**text, **headers})
    assert text_reply(r) == ((0, 4, 0), {})
    assert len(stored(service, a["id"])) == 4

    later = track([6, 8], "dd", fixes[-1].t + timedelta(seconds=2))
    fresh = as_lines(later).encode()
    now = time.time()
    good = signed(a["token"], "a", "POST", url, fresh, at=now)
    refused = {
        "wrong signature": {**good, "X-Driftnav-Signature": "0" * 64},
        "non-hex signature": {**good, "X-Driftnav-Signature": "zz" * 32},
        "non-ASCII signature": {**good, "X-Driftnav-Signature": "é".encode() * 32},
        "empty signature": {**good, "X-Driftnav-Signature": ""},
        "stale timestamp": signed(a["token"], "a", "POST", url, fresh, at=now - WINDOW_S - 5),
        "future timestamp": signed(a["token"], "a", "POST", url, fresh, at=now + WINDOW_S + 5),
        "no timestamp": {k: v for k, v in good.items() if k != "X-Driftnav-Timestamp"},
        "text timestamp": {**good, "X-Driftnav-Timestamp": "yesterday"},
        "other timestamp": {**good, "X-Driftnav-Timestamp": str(int(now) - 1)},
        "altered body": signed(a["token"], "a", "POST", url, fresh + b"\n", at=now),
        "other path": signed(a["token"], "a", "POST", f"{API}/telemetry/osmand", fresh, at=now),
        "other method": signed(a["token"], "a", "PUT", url, fresh, at=now),
        "other drifter's key": signed(b["token"], "a", "POST", url, fresh, at=now),
        "other drifter's name": signed(a["token"], "b", "POST", url, fresh, at=now),
        "unknown drifter": signed(a["token"], "zz", "POST", url, fresh, at=now),
        "no drifter": {k: v for k, v in good.items() if k != "X-Driftnav-Drifter"},
        "sql drifter": {**good, "X-Driftnav-Drifter": "a' OR '1'='1"},
        "NUL in drifter": {**good, "X-Driftnav-Drifter": b"a\x00"},
        "non-ASCII drifter": {**good, "X-Driftnav-Drifter": "ä".encode()},
        "key is the secret itself": signed(
            a["token"], "a", "POST", url, fresh, at=now, key=a["token"].encode()
        ),
    }
    for case, headers in refused.items():
        r = client.post(url, content=fresh, headers={**text, **headers})
        assert r.status_code == 401, (case, r.status_code, r.text)
        assert r.headers["WWW-Authenticate"] == "Bearer" and r.json()["detail"], case
    # A signed body altered after signing is refused, the genuine one taken.
    assert (
        client.post(url, content=fresh.replace(b",D", b",A"), headers={**text, **good}).status_code
        == 401
    )
    assert len(stored(service, a["id"])) == 4 and stored(service, b["id"]) == []
    assert text_reply(client.post(url, content=fresh, headers={**text, **good})) == ((2, 0, 0), {})

    # The query is signed too: ?mode= decides how NMEA fixes are labelled.
    log = "$GPRMC,120000.00,A,3814.4000,N,12131.2000,W,0.4,181.2,010126,,,A*"  # a drift fix the request's mode labels
    checksum = 0
    for byte in log[1:-1].encode():
        checksum ^= byte
    nmea = f"{log}{checksum:02X}\n".encode()
    target = f"{url}?format=nmea&mode=drift"
    headers = signed(a["token"], "a", "POST", target, nmea)
    r = client.post(f"{url}?format=nmea&mode=actuate", content=nmea, headers={**text, **headers})
    assert r.status_code == 401
    r = client.post(target, content=nmea, headers={**text, **headers})
    assert text_reply(r) == ((1, 0, 0), {})
    assert stored(service, a["id"])[-1]["mode"] == "drift"

    # OsmAnd clients that sign name the drifter; a signature for another id is refused.
    lon, lat = lonlat(0, 300)
    stamp = int(seconds_ago(5).timestamp())
    query = f"id=a&lat={lat}&lon={lon}&timestamp={stamp}"
    target = f"{API}/telemetry/osmand?{query}"
    r = client.get(target, headers=signed(a["token"], "a", "GET", target, b""))
    assert r.status_code == 200 and statuses(r.json()) == ["accepted"]
    other = f"{API}/telemetry/osmand?{query.replace('id=a', 'id=b')}"
    r = client.get(other, headers=signed(a["token"], "a", "GET", other, b""))
    assert r.status_code == 403
    assert len(stored(service, a["id"])) == 8 and stored(service, b["id"]) == []
