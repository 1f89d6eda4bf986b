"""The OWASP API Security Top 10 (2023) review's own tests (docs/security.md), on SQLite and
PostgreSQL: rate limits per drifter, per operator token and per client address after failed
authentications (API4, API2); the cap on queued solves and on grid size (API4, API6); CORS
and security headers on every kind of response (API8); no secret in any log (API2, API8);
compressed NetCDF bombs refused before decompression (API4, API10); no request field the
server would fetch (API7) and no secret-looking field in any response schema (API3).
"""

import gzip
import hashlib
import json
import logging
import os
import re
import socket
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import h5netcdf
import httpx
import numpy as np
from sqlalchemy import func, select

from app.api.ratelimit import RateLimits
from app.api.security import redact_target
from app.db.models import Job, PathChoice, TidalWindow, utcnow
from tests.support.telemetry import (
    API,
    as_lines,
    device,
    seconds_ago,
    signed,
    solve,
    track,
    two_drifters,
)
from tests.support.webtools import channel_spec, create_channel_mission, mission_body

ROOT = Path(__file__).resolve().parents[2]
HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
}
API_CSP = "default-src 'none'; frame-ancestors 'none'"


def manifest(service, drifter: dict):
    return service.client.get(
        f"{API}/drifters/{drifter['id']}/manifest", headers=device(drifter["token"])
    )


class StoppedClock:
    """Time for the rate limiter that moves only when the test says: the buckets' refill is
    then exact however slowly the requests run (a 2 tokens/s bucket refilled while a loaded
    CI machine took over 0.5 s for four requests)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


def stop_the_limiters_clock(service) -> StoppedClock:
    """Give ``service`` fresh rate limits, from its own settings, on a stopped clock."""
    clock = StoppedClock()
    service.client.app.state.runtime.limits = RateLimits(service.settings, clock)
    return clock


def retry_after(response) -> int:
    assert response.status_code == 429, response.text
    return int(response.headers["Retry-After"])


# -- API4: rate limits -------------------------------------------------------------------


def test_a_drifter_over_its_burst_gets_429_others_do_not_and_it_recovers(service_factory):
    service = service_factory(rate_device_per_s=2.0, rate_device_burst=3)
    _, a, b = two_drifters(service)
    clock = stop_the_limiters_clock(service)
    for _ in range(3):
        assert manifest(service, a).status_code == 200
    refused = manifest(service, a)
    assert retry_after(refused) == 1  # half a second to the next token, rounded up
    assert "too many requests for drifter 'a'" in refused.json()["detail"]
    assert "2 per second with bursts of 3" in refused.json()["detail"]
    # Every device route takes from the same bucket: posting fixes is refused too, and
    # nothing is stored.
    fixes = as_lines(track([60.0], "d", seconds_ago(30)))
    r = service.client.post(
        f"{API}/telemetry",
        content=fixes,
        headers={**device(a["token"]), "Content-Type": "text/plain"},
    )
    assert r.status_code == 429
    assert service.as_("viewer").get(f"{API}/drifters/{a['id']}/fixes").json() == []
    # Another drifter has its own bucket.
    assert manifest(service, b).status_code == 200
    clock.advance(0.6)  # one token refills in 0.5 s
    assert manifest(service, a).status_code == 200
    assert manifest(service, a).status_code == 429


def test_an_operator_token_over_its_burst_gets_429_others_do_not_and_it_recovers(
    service_factory,
):
    service = service_factory(rate_operator_per_s=2.0, rate_operator_burst=3)
    viewer, admin = service.auth("viewer"), service.auth("admin")
    clock = stop_the_limiters_clock(service)
    for _ in range(3):
        assert service.client.get(f"{API}/missions", headers=viewer).status_code == 200
    refused = service.client.get(f"{API}/missions", headers=viewer)
    assert retry_after(refused) == 1
    assert "too many requests for operator token 'viewer'" in refused.json()["detail"]
    # The limit comes before the role check: a refused role is a request too.
    assert service.client.post(f"{API}/missions", json={}, headers=viewer).status_code == 429
    assert service.client.get(f"{API}/missions", headers=admin).status_code == 200
    clock.advance(0.6)
    assert service.client.get(f"{API}/missions", headers=viewer).status_code == 200
    # Public routes are not limited per token (they take none).
    for _ in range(5):
        assert service.client.get(f"{API}/health").status_code == 200


def test_failed_authentications_are_limited_per_client_address(service_factory):
    service = service_factory(rate_auth_failures_per_s=2.0, rate_auth_failures_burst=3)
    clock = stop_the_limiters_clock(service)
    client = service.client
    client.headers.pop("Authorization", None)
    bad = {"Authorization": "Bearer dn_guessed"}
    for _ in range(3):
        assert client.get(f"{API}/missions", headers=bad).status_code == 401
    refused = client.get(f"{API}/missions", headers=bad)
    assert retry_after(refused) == 1
    assert "client address testclient after failed authentications" in refused.json()["detail"]
    # While the address is over its allowance no credential is checked, so a guess cannot
    # be confirmed: a valid token from it is refused as well ...
    assert client.get(f"{API}/missions", headers=service.auth("viewer")).status_code == 429
    # ... device routes and the OsmAnd query id included; a request without any credential
    # is no guess and keeps its 401.
    assert client.get(f"{API}/telemetry/osmand", params={"id": "dd_guess"}).status_code == 429
    assert client.post(f"{API}/telemetry", headers=bad, content=b"").status_code == 429
    assert client.get(f"{API}/missions").status_code == 401
    clock.advance(1.6)  # the bucket is full again (3 tokens)
    assert client.get(f"{API}/missions", headers=service.auth("viewer")).status_code == 200
    # Unknown OsmAnd ids and bad signatures count like bad tokens.
    assert client.get(f"{API}/telemetry/osmand", params={"id": "dd_guess"}).status_code == 401
    headers = signed("dd_guess", "nobody", "POST", f"{API}/telemetry", b"")
    assert client.post(f"{API}/telemetry", content=b"", headers=headers).status_code == 401
    assert client.get(f"{API}/missions", headers=bad).status_code == 401
    assert client.get(f"{API}/missions", headers=bad).status_code == 429


def test_default_rate_limits_admit_the_load_target_and_a_dashboard(service):
    """The defaults (docs/security.md): 1,000 drifters at one fix per 2 s is 0.5 requests/s
    each, far under 10/s; a dashboard loading 1,000 drifters' histories at once is under the
    operator burst of 2,000."""
    settings = service.settings
    assert settings.rate_device_per_s >= 10 * 0.5 and settings.rate_device_burst >= 50
    assert settings.rate_operator_burst >= 1000 + 10
    viewer = service.auth("viewer")
    for _ in range(200):
        assert service.client.get(f"{API}/fleet", headers=viewer).status_code == 200


# -- API4/API6: queued solves and grid size ---------------------------------------------


def test_solves_beyond_the_queue_cap_are_refused_whole(service_factory):
    # A long lease: the job "another worker" runs below stays running for the whole test.
    service = service_factory(max_queued_jobs=2, job_lease_s=3600.0)
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    alt = {"name": "alt", "shore": ["R1"], "center": ["C"]}
    assert client.post(f"{base}/path-choices", json=alt).status_code == 201
    sessions = service.client.app.state.runtime.sessions
    with sessions.begin() as s:
        window = s.scalar(select(TidalWindow).where(TidalWindow.mission_id == mission["id"]))
        choice = s.scalar(select(PathChoice).where(PathChoice.name == "only"))
        s.add(
            Job(
                mission_id=mission["id"], window_id=window.id, path_choice_id=choice.id,
                method="fast", inputs_hash="0" * 64, spec={}, max_attempts=1,
                created_at=utcnow(), status="running", worker="elsewhere",
                started_at=utcnow(), lease_expires_at=utcnow().replace(year=2100),
            )
        )  # fmt: skip

    def job_rows() -> int:
        with sessions() as s:
            return s.scalar(select(func.count()).select_from(Job))

    r = client.post(f"{base}/solves", json={})  # 2 path choices × 1 window: 1 + 2 > 2
    assert r.status_code == 429, r.text
    assert r.headers["Retry-After"]
    detail = r.json()["detail"]
    assert "holds 1 jobs" in detail and "at most 2" in detail and "would add 2" in detail
    assert job_rows() == 1  # all or nothing: neither job was added
    r = client.post(f"{base}/solves", json={"path_choices": ["alt"]})
    assert r.status_code == 202, r.text
    assert job_rows() == 2


def test_grids_over_the_cell_limit_are_refused(service_factory):
    """The grid cap (max_cells), checked when a mission is created or changed."""
    service = service_factory(max_cells=1000)
    r = service.as_("planner").post(f"{API}/missions", json=mission_body(channel_spec()))
    assert r.status_code == 422, r.text
    assert "cells" in r.json()["detail"] and "1,000" in r.json()["detail"]
    assert service.client.get(f"{API}/missions").json() == []


# -- API8: CORS and security headers ----------------------------------------------------


def assert_security_headers(response, csp: str = API_CSP) -> None:
    for name, value in HEADERS.items():
        assert response.headers.get(name) == value, (name, response.status_code, response.url)
    assert response.headers.get("Content-Security-Policy") == csp, response.url


def test_no_cors_headers_unless_origins_are_configured(service):
    origin = {"Origin": "https://elsewhere.example"}
    r = service.client.get(f"{API}/missions", headers={**origin, **service.auth("viewer")})
    assert r.status_code == 200 and "access-control-allow-origin" not in r.headers
    preflight = {**origin, "Access-Control-Request-Method": "POST"}
    r = service.client.options(f"{API}/missions", headers=preflight)
    assert "access-control-allow-origin" not in r.headers and r.status_code == 405


def test_cors_admits_exactly_the_configured_origins(service_factory):
    allowed = "https://ops.example.org"
    service = service_factory(cors_origins=f"{allowed}, https://other.example.org/")
    client = service.client
    client.headers.pop("Authorization", None)
    preflight = {
        "Origin": allowed,
        "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "authorization, content-type",
    }
    r = client.options(f"{API}/missions", headers=preflight)
    assert r.status_code == 200, r.text
    assert r.headers["access-control-allow-origin"] == allowed
    assert {"authorization", "content-type", "if-none-match", "range"} <= {
        h.strip().lower() for h in r.headers["access-control-allow-headers"].split(",")
    }
    assert "POST" in r.headers["access-control-allow-methods"]
    assert "access-control-allow-credentials" not in r.headers  # bearer tokens, no cookies
    assert_security_headers(r)
    r = client.get(f"{API}/missions", headers={"Origin": allowed, **service.auth("viewer")})
    assert r.status_code == 200 and r.headers["access-control-allow-origin"] == allowed
    exposed = {h.strip().lower() for h in r.headers["access-control-expose-headers"].split(",")}
    assert {"etag", "content-range", "retry-after"} <= exposed
    # The second origin, configured with a trailing slash, is admitted as the origin it is.
    other = {"Origin": "https://other.example.org", "Access-Control-Request-Method": "GET"}
    r = client.options(f"{API}/missions", headers=other)
    assert r.headers["access-control-allow-origin"] == "https://other.example.org"
    # Any other origin gets no Access-Control-Allow-Origin, on preflight or request.
    for origin in ("https://evil.example", "https://ops.example.org.evil.example", "null"):
        r = client.options(f"{API}/missions", headers={**preflight, "Origin": origin})
        assert r.status_code == 400 and "access-control-allow-origin" not in r.headers, origin
        r = client.get(f"{API}/missions", headers={"Origin": origin, **service.auth("viewer")})
        assert "access-control-allow-origin" not in r.headers, origin


def test_security_headers_on_every_kind_of_api_response(service_factory):
    service = service_factory(max_body_bytes=2048, rate_operator_burst=1000)
    client = service.as_("planner")
    mission = create_channel_mission(client)
    client.headers.pop("Authorization", None)
    planner = service.auth("planner")
    responses = {
        "json": client.get(f"{API}/missions", headers=planner),
        "public json": client.get(f"{API}/health"),
        "openapi": client.get(f"{API}/openapi.json"),
        "401": client.get(f"{API}/missions"),
        "404": client.get(f"{API}/missions/999999", headers=planner),
        "unknown api path": client.get(f"{API}/no-such-thing"),
        "405": client.delete(f"{API}/health"),
        "422": client.post(f"{API}/missions", json={"name": 5}, headers=planner),
        "413": client.post(f"{API}/missions", content=b"x" * 4096, headers=planner),
    }
    for case, r in responses.items():
        assert r.status_code == int(case) if case.isdigit() else r.status_code < 500, case
        assert_security_headers(r)
        assert r.headers["Cache-Control"] == "no-store", case
    docs = client.get(f"{API}/docs")
    assert_security_headers(docs, csp="frame-ancestors 'none'")  # Swagger UI's CDN scripts
    solve(service, mission["id"])
    (policy,) = service.as_("viewer").get(f"{API}/missions/{mission['id']}/policies").json()
    url = f"{API}/policies/{policy['id']}/file"
    # A 500 (the stored file no longer matches its hash) carries them too.
    path = service.client.app.state.runtime.store.path("policies", policy["sha256"])
    original = path.read_bytes()
    mode = path.stat().st_mode
    try:
        path.chmod(0o644)
        path.write_bytes(original[:-1] + bytes([original[-1] ^ 1]))
        broken = client.get(url, headers=planner)
        assert broken.status_code == 500, broken.text
        assert_security_headers(broken)
        assert broken.headers["Cache-Control"] == "no-store"
    finally:
        path.write_bytes(original)
        path.chmod(mode)
    # The policy file keeps its own revalidation policy (ETag, 304, Range).
    full = client.get(url, headers=planner)
    assert full.status_code == 200 and full.headers["ETag"] == f'"{policy["sha256"]}"'
    cached = client.get(url, headers={**planner, "If-None-Match": full.headers["ETag"]})
    part = client.get(url, headers={**planner, "Range": "bytes=10-"})
    assert (cached.status_code, part.status_code) == (304, 206)
    assert part.content == full.content[10:]
    for r in (full, cached, part):
        assert_security_headers(r)
        assert r.headers["Cache-Control"] == "private, max-age=0, must-revalidate"


# -- API2/API8: no secrets in logs ------------------------------------------------------


def test_the_access_log_redacts_secret_query_parameters():
    assert redact_target("/api/v1/telemetry/osmand?id=dd_secret&lat=1&lon=2") == (
        "/api/v1/telemetry/osmand?id=[redacted]&lat=1&lon=2"
    )
    assert redact_target("/x?lat=1&DeviceId=dd_s&token=t") == (
        "/x?lat=1&DeviceId=[redacted]&token=[redacted]"
    )
    assert redact_target("/api/v1/jobs?mission_id=3&status=running") == (
        "/api/v1/jobs?mission_id=3&status=running"
    )


def secrets_and_hashes(*secrets: str) -> list[str]:
    """Each secret and its SHA-256 hex (the stored hash, which is also the HMAC key)."""
    return [x for s in secrets for x in (s, hashlib.sha256(s.encode()).hexdigest())]


def exercise(client, base: str, admin: str, mission_id: int) -> list[str]:
    """Requests with every kind of credential; returns the secrets they used or made."""
    auth = {"Authorization": f"Bearer {admin}"}
    r = client.post(f"{base}/tokens", json={"name": "made", "role": "planner"}, headers=auth)
    assert r.status_code == 201, r.text
    made = r.json()["token"]
    planner = {"Authorization": f"Bearer {made}"}
    r = client.post(
        f"{base}/drifters",
        json={"name": "logd", "mission_id": mission_id, "path_choice": "only"},
        headers=planner,
    )
    assert r.status_code == 201, r.text
    drifter = r.json()
    old = drifter["token"]
    r = client.post(f"{base}/drifters/{drifter['id']}/token", headers=planner)
    assert r.status_code == 200, r.text
    secret = r.json()["token"]
    assert (
        client.get(f"{base}/drifters/{drifter['id']}/manifest", headers=device(old)).status_code
        == 401
    )
    assert (
        client.get(f"{base}/drifters/{drifter['id']}/manifest", headers=device(secret)).status_code
        == 200
    )
    body = as_lines(track([60.0, 60.0], "dd", seconds_ago(60))).encode()
    text = {"Content-Type": "text/plain"}
    r = client.post(f"{base}/telemetry", content=body, headers={**device(secret), **text})
    assert r.status_code == 200, r.text
    path = "/api/v1/telemetry"
    body = as_lines(track([60.0], "d", seconds_ago(30), y0=650.0)).encode()
    r = client.post(f"{base}/telemetry", content=body,
                    headers={**signed(secret, "logd", "POST", path, body), **text})  # fmt: skip
    assert r.status_code == 200, r.text
    lon, lat = -121.5, 38.2
    r = client.get(f"{base}/telemetry/osmand",
                   params={"id": secret, "lat": lat, "lon": lon, "timestamp": int(time.time())})  # fmt: skip
    assert r.status_code == 200, r.text
    assert (
        client.get(f"{base}/missions", headers={"Authorization": f"Bearer {secret}x"}).status_code
        == 401
    )
    r = client.get(f"{base}/tokens", headers=auth)
    made_id = next(t["id"] for t in r.json() if t["name"] == "made")
    assert client.delete(f"{base}/tokens/{made_id}", headers=auth).status_code == 204
    assert client.get(f"{base}/missions", headers=planner).status_code == 401
    return [made, old, secret]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_secret_reaches_the_server_output(tmp_path):
    """`driftnav serve` as in production (uvicorn, access log on) on stdout and stderr."""
    data_dir = tmp_path / "data"
    port = _free_port()
    env = {**os.environ, "DRIFTNAV_DATA_DIR": str(data_dir), "DRIFTNAV_PORT": str(port),
           "DRIFTNAV_SEED_DEMO": "false"}  # fmt: skip
    for name in ("DRIFTNAV_DATABASE_URL", "DRIFTNAV_DASK_SCHEDULER"):
        env.pop(name, None)
    created = subprocess.run(
        [sys.executable, "-m", "app.cli", "token", "create", "--name", "ops", "--role", "admin"],
        env=env, cwd=ROOT, capture_output=True, text=True, check=True,
    )  # fmt: skip
    admin = created.stdout.strip().split()[-1]
    assert admin.startswith("dn_"), created.stdout
    out_path, err_path = tmp_path / "stdout", tmp_path / "stderr"
    with out_path.open("w") as out, err_path.open("w") as err:
        process = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve"], env=env, cwd=ROOT, stdout=out, stderr=err
        )
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 60
            while True:
                assert process.poll() is None, err_path.read_text()
                try:
                    if httpx.get(f"{base}/api/v1/health", timeout=2).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                assert time.monotonic() < deadline, "server did not become healthy"
                time.sleep(0.2)
            with httpx.Client(base_url=base, timeout=30) as client:
                spec = channel_spec()
                auth = {"Authorization": f"Bearer {admin}"}
                r = client.post("/api/v1/missions", json=mission_body(spec), headers=auth)
                assert r.status_code == 201, r.text
                mid = r.json()["id"]
                regions = spec["mission"]["regions"]
                r = client.put(f"/api/v1/missions/{mid}/regions", json=regions, headers=auth)
                assert r.status_code == 200, r.text
                for choice in spec["choices"]:
                    r = client.post(
                        f"/api/v1/missions/{mid}/path-choices", json=choice, headers=auth
                    )
                    assert r.status_code == 201, r.text
                used = exercise(client, "/api/v1", admin, mid)
        finally:
            process.terminate()
            process.wait(timeout=30)
    output = out_path.read_text() + err_path.read_text()
    assert "GET /api/v1/telemetry/osmand?id=[redacted]&" in output, output  # the log is on
    assert "POST /api/v1/telemetry HTTP/1.1" in output
    for secret in secrets_and_hashes(admin, *used):
        assert secret not in output, secret


def test_the_proxys_access_log_has_no_query_strings():
    """deploy/nginx's log format writes the path without its query (where OsmAnd clients put
    the device secret); nginx's variables that carry the query are not in it."""
    template = (ROOT / "deploy/nginx/default.conf.template").read_text()
    (log_format,) = re.findall(r"^log_format\b[^;]*;", template, re.M)
    assert "$uri" in log_format
    for variable in ("$request ", '$request"', "$request_uri", "$args", "$query_string", "$arg_"):
        assert variable not in log_format, variable


def test_no_secret_reaches_the_logs_at_debug(service, caplog):
    """Every logger of the service at DEBUG, and SQLAlchemy's statement log (off by default,
    which an operator might turn on) at INFO: statements, with their parameters hidden.
    (At DEBUG SQLAlchemy also logs result rows, stored hashes included: docs/security.md
    says never to turn that on in production.) httpx is the test's own client."""
    client = service.as_("planner")
    mission = create_channel_mission(client)
    client.headers.pop("Authorization", None)
    caplog.set_level(logging.DEBUG)
    caplog.set_level(logging.INFO, logger="sqlalchemy")
    used = exercise(client, API, service.tokens["admin"], mission["id"])
    records = [r for r in caplog.records if not r.name.startswith("httpx")]
    logged = "\n".join(f"{r.name} {r.getMessage()} {r.exc_text or ''}" for r in records)
    assert "api_tokens.token_hash = " in logged  # the lookups by hash were logged ...
    for secret in secrets_and_hashes(*service.tokens.values(), *used):
        assert secret not in logged, secret  # ... without their parameters


# -- API4/API10: compressed NetCDF bombs ------------------------------------------------


def bomb(path: Path, n: int) -> Path:
    """A NetCDF4 file of about a megabyte whose x axis and u, v decompress to ``8 n`` bytes
    each: one zlib chunk of zeros written, the rest unwritten (the fill value)."""
    chunk = 2**20
    with h5netcdf.File(path, "w") as f:
        f.dimensions = {"y": 1, "x": n}
        x = f.create_variable("x", ("x",), "f8", chunks=(chunk,), compression="gzip")
        x[:chunk] = np.zeros(chunk)
        f.create_variable("y", ("y",), "f8")[:] = [0.0]
        for name in ("u", "v"):
            var = f.create_variable(name, ("y", "x"), "f8", chunks=(1, chunk), compression="gzip")
            var[0, :chunk] = np.zeros(chunk)
            var.attrs["units"] = "m/s"
    return path


def test_a_compressed_netcdf_bomb_is_refused_before_decompressing(service, tmp_path):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    path = bomb(tmp_path / "bomb.nc", 2**28)  # 2 GiB per variable once decompressed
    assert path.stat().st_size < 4 * 2**20
    tracemalloc.start()
    try:
        r = client.post(
            f"{API}/missions/{mission['id']}/flow-files",
            files={"file": ("bomb.nc", path.read_bytes(), "application/x-netcdf")},
        )
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert re.search(r"variable '(u|v|x)'", detail) and "2,147,483,648 bytes" in detail, detail
    assert "limit of 268,435,456" in detail, detail
    assert peak < 64 * 2**20, peak  # nothing was decompressed
    assert client.get(f"{API}/missions/{mission['id']}/flow-files").json() == []


def test_compressed_request_bodies_are_not_inflated(service):
    """No parser decodes Content-Encoding: a gzip body is refused as the bytes it is, so a
    small body cannot become a large one behind the size limit."""
    _, a, _ = two_drifters(service)
    fixes = as_lines(track([60.0], "d", seconds_ago(30))).encode()
    # The format is named: guessed, compressed bytes holding a '$' (which they do in about a
    # third of runs, the fixes' times changing them) would be read as NMEA, which skips what is
    # not a sentence without a reason, and the answer below would not name a DN1 line.
    r = service.client.post(
        f"{API}/telemetry?format=lines",
        content=gzip.compress(fixes),
        headers={**device(a["token"]), "Content-Type": "text/plain", "Content-Encoding": "gzip"},
    )
    # Read as the text it claims to be: compressed bytes, so no line is a fix.
    assert r.status_code == 200, r.text
    assert r.text.startswith("OK 0 0 ") and "not a DN1 line" in r.text, r.text
    assert service.as_("viewer").get(f"{API}/drifters/{a['id']}/fixes").json() == []


# -- API7 and API3: the OpenAPI schema ---------------------------------------------------


def _resolve(schema: dict, spec: dict) -> dict:
    while "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        schema = spec["components"]["schemas"][name]
    return schema


def _fields(schema: dict, spec: dict, seen: frozenset = frozenset()):
    """(property name, its schema) of every object property reachable from ``schema``."""
    if "$ref" in schema:
        name = schema["$ref"]
        if name in seen:
            return
        yield from _fields(_resolve(schema, spec), spec, seen | {name})
        return
    for key in ("anyOf", "oneOf", "allOf", "prefixItems"):
        for sub in schema.get(key, []):
            yield from _fields(sub, spec, seen)
    for key in ("items", "additionalProperties"):
        if isinstance(schema.get(key), dict):
            yield from _fields(schema[key], spec, seen)
    for name, sub in schema.get("properties", {}).items():
        yield name, _resolve(sub, spec)
        yield from _fields(sub, spec, seen)


def _operations(spec: dict):
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            yield path, method, operation


URL_NAME = re.compile(r"url|uri|href|link|host|callback|webhook|endpoint|server|fetch", re.I)
URL_FORMATS = {"uri", "url", "iri", "uri-reference", "iri-reference", "hostname", "ipv4", "ipv6"}


def test_no_request_field_is_a_url_the_server_would_fetch(service):
    """API7: every parameter and request body field, recursively, is checked for a URL-like
    name or format. The server fetches nothing it is given (docs/security.md)."""
    spec = service.client.get(f"{API}/openapi.json").json()
    found = []
    for path, method, operation in _operations(spec):
        for parameter in operation.get("parameters", []):
            fmt = _resolve(parameter.get("schema", {}), spec).get("format")
            if URL_NAME.search(parameter["name"]) or fmt in URL_FORMATS:
                found.append((method, path, parameter["name"]))
        for content in operation.get("requestBody", {}).get("content", {}).values():
            for name, schema in _fields(content.get("schema", {}), spec):
                if URL_NAME.search(name) or schema.get("format") in URL_FORMATS:
                    found.append((method, path, name))
    assert found == []
    # The check sees nested fields: it would catch a URL field in a response-like schema.
    names = {n for n, _ in _fields({"$ref": "#/components/schemas/PolicyOut"}, spec)}
    assert "url" in names


SECRET_NAME = re.compile(r"token|secret|passw|credential|api_?key|signature|hash|salt", re.I)
ONE_TIME = {
    ("post", "/api/v1/tokens", "token"),  # create_api_token: shown once
    ("post", "/api/v1/drifters", "token"),  # register_drifter: the new device secret
    ("post", "/api/v1/drifters/{drifter_id}/token", "token"),  # rotate_drifter_token
}
CONTENT_DIGESTS = {"inputs_hash"}  # SHA-256 of a mission's public inputs, not of a secret


def test_no_response_carries_a_secret_but_the_one_time_creations(service):
    """API3: every property of every response schema (nested included) of every operation."""
    spec = service.client.get(f"{API}/openapi.json").json()
    found = set()
    for path, method, operation in _operations(spec):
        for response in operation.get("responses", {}).values():
            for content in response.get("content", {}).values():
                for name, _ in _fields(content.get("schema", {}), spec):
                    if SECRET_NAME.search(name) and name not in CONTENT_DIGESTS:
                        found.add((method, path, name))
    assert found == ONE_TIME
    # And the stored hashes are never what a listing shows.
    listing = json.dumps(service.as_("admin").get(f"{API}/tokens").json())
    for token in service.tokens.values():
        assert hashlib.sha256(token.encode()).hexdigest() not in listing
        assert token not in listing
