"""Operator auth on every route, the tokens API and `driftnav token create`, on both databases.

Precedence, as measured on this FastAPI: the body-size middleware runs first (413 before
401); then FastAPI reads the body, so malformed JSON is a 422 even without a token; then the
dependencies run, so auth (401/403) comes before path, query and body validation (422) and
before any lookup (404). Auth failures therefore never depend on whether an id exists.
"""

import hashlib
import os
import re
import subprocess
import sys
from pathlib import Path

from fastapi.routing import APIRoute, iter_route_contexts
from sqlalchemy import select

from app.db.models import ApiToken, FlowFile, Job, Region
from tests.support.webtools import channel_spec, create_channel_mission

API = "/api/v1"
# /config: the tile URL and input limits, which the page needs before login (test_config_api.py).
PUBLIC = {f"{API}/health", f"{API}/config", f"{API}/openapi.json", f"{API}/docs"}
# Drifters post telemetry with their own device secrets (tests/web/test_telemetry_api.py).
DEVICE_ONLY = {f"{API}/telemetry", f"{API}/telemetry/osmand"}
STREAMS = {f"{API}/stream"}  # an admitted request never ends (test_telemetry_api.py reads it)
MUTATING = {"POST", "PUT", "PATCH", "DELETE"}
ROLES = ("viewer", "planner", "admin")
NO_SUCH_ID = 424242  # no row has it, so an admitted request never changes anything
TOKEN = re.compile(r"dn_[A-Za-z0-9_-]{43}")


def api_routes(app) -> list[tuple[str, str, str]]:
    """(method, path template, URL with the path parameters filled) of every API route."""
    routes = []
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if not isinstance(route, APIRoute) or context.path in PUBLIC | DEVICE_ONLY:
            continue
        assert context.path.startswith(API + "/"), context.path
        values = {
            p.name: NO_SUCH_ID if p.field_info.annotation is int else "nope"
            for p in route.dependant.path_params
        }
        for method in sorted(context.methods):
            routes.append((method, context.path, context.path.format(**values)))
    return routes


def needed_role(method: str, path: str) -> str:
    """The access policy: tokens are admin business; reading is for viewers; changing
    anything needs a planner."""
    if path.startswith(f"{API}/tokens"):
        return "admin"
    return "planner" if method in MUTATING else "viewer"


def call(service, method: str, url: str, authorization: str | None = None, **kwargs):
    """A request with exactly this Authorization header (none when None)."""
    service.client.headers.pop("Authorization", None)
    headers = kwargs.pop("headers", {})
    if authorization is not None:
        headers["Authorization"] = authorization
    return service.client.request(method, url, headers=headers, **kwargs)


def revoked_token(service) -> str:
    admin = service.auth("admin")
    r = service.client.post(f"{API}/tokens", json={"name": "gone", "role": "admin"}, headers=admin)
    assert r.status_code == 201, r.text
    assert service.client.delete(f"{API}/tokens/{r.json()['id']}", headers=admin).status_code == 204
    return r.json()["token"]


def test_the_route_table_is_complete(service):
    routes = api_routes(service.client.app)
    keys = {(m, p) for m, p, _ in routes}
    # The enumeration must see routes of every router, or the matrix below proves little.
    for expected in [
        ("GET", f"{API}/missions"),
        ("PUT", f"{API}/missions/{{mission_id}}/regions"),
        ("POST", f"{API}/missions/{{mission_id}}/regions/kml"),
        ("POST", f"{API}/missions/{{mission_id}}/flow-files"),
        ("POST", f"{API}/missions/{{mission_id}}/solves"),
        ("POST", f"{API}/jobs/{{job_id}}/cancel"),
        ("GET", f"{API}/policies/{{policy_id}}/file"),
        ("GET", f"{API}/drifters/{{drifter_id}}/manifest"),
        ("DELETE", f"{API}/tokens/{{token_id}}"),
        ("GET", f"{API}/missions/{{mission_id}}/windows/{{name}}/flow"),
        ("GET", f"{API}/policies/{{policy_id}}/sample"),
        ("GET", f"{API}/policies/{{policy_id}}/feasibility"),
        ("POST", f"{API}/missions/{{mission_id}}/simulations"),
        ("POST", f"{API}/missions/{{mission_id}}/publish"),
        ("GET", f"{API}/missions/{{mission_id}}/publications"),
    ]:
        assert expected in keys
    assert len(routes) >= 35
    assert sum(m in MUTATING for m, _, _ in routes) >= 18


def test_every_route_refuses_missing_bad_and_revoked_tokens(service_factory):
    # Each route's own 401, not the 429 of too many failures from one address
    # (tests/web/test_security.py shows that limit).
    service = service_factory(rate_auth_failures_burst=10_000)
    revoked = revoked_token(service)
    bad = {
        "no header": None,
        "basic scheme": "Basic dmlld2VyOnZpZXdlcg==",
        "empty bearer": "Bearer ",
        "garbage": "Bearer not-a-token",
        "hash as token": f"Bearer {hashlib.sha256(service.tokens['admin'].encode()).hexdigest()}",
        "revoked": f"Bearer {revoked}",
    }
    for method, path, url in api_routes(service.client.app):
        for case, authorization in bad.items():
            r = call(service, method, url, authorization)
            assert r.status_code == 401, (method, path, case, r.status_code, r.text)
            assert r.headers["WWW-Authenticate"] == "Bearer", (method, path, case)
            detail = r.json()["detail"]
            assert ("missing bearer token" if case in {"no header", "basic scheme",
                    "empty bearer"} else "unknown or revoked token") in detail  # fmt: skip


def test_role_matrix(service):
    for method, path, url in api_routes(service.client.app):
        needed = needed_role(method, path)
        for role in ROLES:
            if path in STREAMS and ROLES.index(role) >= ROLES.index(needed):
                continue
            r = call(service, method, url, f"Bearer {service.tokens[role]}")
            if ROLES.index(role) < ROLES.index(needed):
                assert r.status_code == 403, (method, path, role, r.status_code, r.text)
                assert f"needs the {needed} role" in r.json()["detail"], r.text
                assert f"has {role}" in r.json()["detail"]
            else:  # admitted: what follows is the route's own answer to an unknown id
                assert r.status_code not in (401, 403), (method, path, role, r.text)
                assert r.status_code in (200, 404, 422), (method, path, role, r.text)
    # The admitted requests changed nothing: all three tokens still work and no rows appeared.
    for role in ROLES:
        assert (
            call(service, "GET", f"{API}/missions", f"Bearer {service.tokens[role]}").json() == []
        )


def test_bearer_scheme_is_case_insensitive(service):
    for scheme in ("Bearer", "bearer", "BEARER"):
        r = call(service, "GET", f"{API}/missions", f"{scheme} {service.tokens['viewer']}")
        assert r.status_code == 200, scheme


def test_auth_comes_before_validation_and_lookups(service):
    viewer = f"Bearer {service.tokens['viewer']}"
    # An invalid path parameter, an unknown id, a body of the wrong shape: still 401 / 403.
    assert call(service, "GET", f"{API}/missions/abc").status_code == 401
    assert call(service, "DELETE", f"{API}/missions/abc", viewer).status_code == 403
    assert call(service, "DELETE", f"{API}/missions/{NO_SUCH_ID}", viewer).status_code == 403
    r = call(service, "POST", f"{API}/missions", viewer, json={"name": 5})
    assert r.status_code == 403 and "planner" in r.json()["detail"]
    r = call(service, "POST", f"{API}/missions/1/flow-files", files={"file": ("a.csv", b"x")})
    assert r.status_code == 401
    # Documented exception: FastAPI decodes a JSON body before it runs any dependency, so
    # malformed JSON is refused as such (422) even without a token. It reveals nothing.
    r = call(service, "POST", f"{API}/missions", content=b"{not json",
             headers={"content-type": "application/json"})  # fmt: skip
    assert r.status_code == 422
    assert r.json()["errors"][0]["type"] == "json_invalid"
    assert "JSON" in r.json()["detail"]


def test_viewer_cannot_change_regions_or_enqueue_solves(service):
    mission = create_channel_mission(service.as_("planner"))
    base = f"{API}/missions/{mission['id']}"
    before = service.client.get(f"{base}/regions").json()
    viewer = f"Bearer {service.tokens['viewer']}"
    spec = channel_spec()
    changed = {"type": "FeatureCollection", "features": spec["mission"]["regions"]["features"]}
    changed["features"][1]["properties"] = {"label": "C", "note": "viewer was here"}
    attempts = [
        ("PUT", f"{base}/regions", {"json": changed}),
        ("POST", f"{base}/solves", {"json": {}}),
        ("POST", f"{base}/solves", {"json": {"windows": ["all-day"], "method": "levelset"}}),
        ("POST", f"{base}/regions/kml", {"files": {"file": ("r.kml", b"<kml/>")}}),
        ("POST", f"{base}/flow-files", {"files": {"file": ("f.csv", b"lon,lat,u,v\n")}}),
        ("PATCH", base, {"json": {"a_max": 2.0}}),
        ("DELETE", f"{base}/path-choices/only", {}),
    ]
    for method, url, kwargs in attempts:
        r = call(service, method, url, viewer, **kwargs)
        assert r.status_code == 403, (method, url, r.text)
        assert "needs the planner role" in r.json()["detail"]
    # Nothing changed, through the API and in the database.
    planner = service.as_("planner")
    assert planner.get(f"{base}/regions").json() == before
    assert planner.get(base).json()["a_max"] == mission["a_max"]
    assert [c["name"] for c in planner.get(f"{base}/path-choices").json()] == ["only"]
    assert planner.get(f"{API}/jobs").json() == []
    with service.client.app.state.runtime.sessions() as session:
        assert session.scalars(select(Job)).all() == []
        assert session.scalars(select(FlowFile)).all() == []
        labels = session.scalars(select(Region.label).order_by(Region.position)).all()
        assert labels == ["R1", "C"]
        assert all("note" not in p for p in session.scalars(select(Region.properties)))
    # The same region upload from a planner goes through: the refusal was the role.
    r = planner.put(f"{base}/regions", json=changed)
    assert r.status_code == 200 and r.json()["features"][1]["properties"]["note"]


# -- tokens API -------------------------------------------------------------------------


def test_created_token_is_shown_once_and_stored_hashed(service):
    admin = service.as_("admin")
    r = admin.post(f"{API}/tokens", json={"name": "field laptop", "role": "planner"})
    assert r.status_code == 201, r.text
    created = r.json()
    secret = created["token"]
    assert TOKEN.fullmatch(secret), secret
    assert created["role"] == "planner" and created["name"] == "field laptop"
    assert created["revoked_at"] is None
    # Listings never carry a secret, new or old.
    r = admin.get(f"{API}/tokens")
    assert r.status_code == 200
    listed = r.json()
    assert [t["name"] for t in listed] == ["viewer", "planner", "admin", "field laptop"]
    assert not any("token" in t for t in listed)
    for value in [secret, *service.tokens.values()]:
        assert value not in r.text
    # The database holds the SHA-256 of the secret, and the secret nowhere.
    with service.client.app.state.runtime.sessions() as session:
        row = session.get(ApiToken, created["id"])
        assert row.token_hash == hashlib.sha256(secret.encode()).hexdigest()
        stored = [str(getattr(row, c.key)) for c in ApiToken.__table__.columns]
        assert not any(secret in value or secret[3:] in value for value in stored)
        hashes = session.scalars(select(ApiToken.token_hash)).all()
        assert len(set(hashes)) == 4 and all(re.fullmatch(r"[0-9a-f]{64}", h) for h in hashes)
    # The secret works, with the role it was made for.
    r = call(service, "GET", f"{API}/jobs", f"Bearer {secret}")
    assert r.status_code == 200
    r = call(service, "GET", f"{API}/tokens", f"Bearer {secret}")
    assert r.status_code == 403 and "needs the admin role" in r.json()["detail"]
    assert "'field laptop' has planner" in r.json()["detail"]


def test_revoked_token_stops_at_once_and_revoking_twice_is_harmless(service):
    admin = service.as_("admin")
    created = admin.post(f"{API}/tokens", json={"name": "x", "role": "viewer"}).json()
    bearer = f"Bearer {created['token']}"
    assert call(service, "GET", f"{API}/missions", bearer).status_code == 200
    admin = service.as_("admin")
    assert admin.delete(f"{API}/tokens/{created['id']}").status_code == 204
    r = call(service, "GET", f"{API}/missions", bearer)
    assert r.status_code == 401 and "revoked" in r.json()["detail"]
    admin = service.as_("admin")
    revoked_at = {t["id"]: t["revoked_at"] for t in admin.get(f"{API}/tokens").json()}
    assert revoked_at[created["id"]] is not None
    assert [i for i, at in revoked_at.items() if at is not None] == [created["id"]]
    r = admin.delete(f"{API}/tokens/{created['id']}")
    assert r.status_code == 204 and r.content == b""
    again = {t["id"]: t["revoked_at"] for t in admin.get(f"{API}/tokens").json()}
    assert again == revoked_at  # the first revocation time is kept
    assert call(service, "GET", f"{API}/missions", bearer).status_code == 401
    r = service.as_("admin").delete(f"{API}/tokens/{NO_SUCH_ID}")
    assert r.status_code == 404 and str(NO_SUCH_ID) in r.json()["detail"]


def test_an_admin_can_revoke_its_own_token(service):
    admin = service.as_("admin")
    me = next(t for t in admin.get(f"{API}/tokens").json() if t["name"] == "admin")
    assert admin.delete(f"{API}/tokens/{me['id']}").status_code == 204
    assert admin.get(f"{API}/tokens").status_code == 401


def test_bad_token_requests(service):
    admin = service.as_("admin")
    cases = [
        ({"name": "x", "role": "root"}, "role"),
        ({"name": "", "role": "viewer"}, "name"),
        ({"name": "x" * 65, "role": "viewer"}, "name"),
        ({"name": "   ", "role": "viewer"}, "token name"),
        ({"name": "nul\x00byte", "role": "viewer"}, "control characters"),
        ({"name": "bell\x07", "role": "viewer"}, "control characters"),
        ({"name": "x", "role": "viewer", "token": "dn_chosen"}, "token"),
        ({"role": "viewer"}, "name"),
    ]
    for body, word in cases:
        r = admin.post(f"{API}/tokens", json=body)
        assert r.status_code == 422, (body, r.text)
        assert word in str(r.json()["detail"]), (body, r.text)
    assert len(admin.get(f"{API}/tokens").json()) == 3


def _cli(service, *args: str) -> subprocess.CompletedProcess:
    """`driftnav …` in a fresh process, configured by environment for this test's service."""
    script = Path(sys.executable).with_name("driftnav")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "app.cli"]
    env = {
        **os.environ,
        "DRIFTNAV_DATABASE_URL": service.settings.url,
        "DRIFTNAV_DATA_DIR": str(service.settings.data_dir),
    }
    return subprocess.run(
        [*command, *args], env=env, capture_output=True, text=True, timeout=120, check=False
    )


def test_cli_token_create_prints_one_working_token(service):
    done = _cli(service, "token", "create", "--role", "viewer", "--name", "cli viewer")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 1 and TOKEN.fullmatch(lines[0]), done.stdout
    bearer = f"Bearer {lines[0]}"
    assert call(service, "GET", f"{API}/missions", bearer).status_code == 200
    r = call(service, "POST", f"{API}/missions", bearer, json={})
    assert r.status_code == 403 and "'cli viewer' has viewer" in r.json()["detail"]
    with service.client.app.state.runtime.sessions() as session:
        row = session.scalar(select(ApiToken).where(ApiToken.name == "cli viewer"))
        assert row.role == "viewer"
        assert row.token_hash == hashlib.sha256(lines[0].encode()).hexdigest()
    # Refused input prints no token.
    done = _cli(service, "token", "create", "--role", "root")
    assert done.returncode == 2 and done.stdout == "" and "root" in done.stderr
    done = _cli(service, "token", "create", "--role", "viewer", "--name", "tab\there")
    assert done.returncode == 2 and done.stdout == "", done.stdout
    assert "control characters" in done.stderr
