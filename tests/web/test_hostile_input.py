"""Hostile and extreme input from token holders (issue 13): bounded work per request, finite
and ranged numbers, addressable names; on SQLite and PostgreSQL.

The work a request causes is counted, not timed: the validation errors the schema produces and
the bytes of the error answer, which must not grow with the input.
"""

import json
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.api.app import create_app
from app.api.errors import MAX_REPORTED_ERRORS
from app.api.schemas import MissionIn, SolveRequest, TokenIn
from app.settings import Settings
from tests.support.webtools import (
    channel_spec,
    create_channel_mission,
    mission_body,
    wait_for_jobs,
    window_body,
)

API = "/api/v1"
ERROR_BODY_BOUND = 16 * 1024
"""Bytes an error answer may take whatever the request held (the bodies below are 0.5 MB)."""


def _unknown_keys(body: dict, count: int) -> dict:
    return {**body, **{f"k{i}": i for i in range(count)}}


def _error_count(model, body) -> int:
    try:
        model.model_validate(body)
    except ValueError as error:
        return error.error_count()
    return 0


HOSTILE_BODIES = [
    (MissionIn, "/missions", lambda: _unknown_keys(mission_body(channel_spec()), 50_000)),
    (MissionIn, "/missions", lambda: _unknown_keys({}, 50_000)),
    (SolveRequest, "/missions/{id}/solves", lambda: {"windows": [1] * 50_000}),
    (SolveRequest, "/missions/{id}/solves", lambda: {"path_choices": ["p"] * 50_000}),
    (TokenIn, "/tokens", lambda: _unknown_keys({"name": "t", "role": "viewer"}, 50_000)),
    (TokenIn, "/tokens", lambda: {"name": "x" * 400_000, "role": "viewer"}),
    (MissionIn, "/missions", lambda: {"k" * 400_000: 1}),
]


@pytest.mark.parametrize("case", range(len(HOSTILE_BODIES)))
def test_huge_bodies_cause_bounded_validation_work(service, case):
    model, path, make = HOSTILE_BODIES[case]
    body = make()
    assert len(json.dumps(body)) > 100_000
    assert _error_count(model, body) <= MAX_REPORTED_ERRORS
    client = service.as_("admin")
    mission = create_channel_mission(client)
    r = client.post(API + path.format(id=mission["id"]), json=body)
    assert r.status_code == 422, r.text[:300]
    assert len(r.content) <= ERROR_BODY_BOUND, len(r.content)
    assert 1 <= len(r.json()["errors"]) <= MAX_REPORTED_ERRORS
    assert r.json()["detail"]


def test_a_few_unknown_fields_are_each_named(service):
    client = service.as_("planner")
    body = {**mission_body(channel_spec()), "surprise": 1, "other": 2}
    r = client.post(f"{API}/missions", json=body)
    assert r.status_code == 422
    assert "surprise: Extra inputs are not permitted" in r.json()["detail"]
    assert "other: Extra inputs are not permitted" in r.json()["detail"]


def test_many_errors_are_cut_and_counted(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    body = {"name": "p", "shore": [""] * 100, "center": [""] * 100}
    r = client.post(f"{API}/missions/{mission['id']}/path-choices", json=body)
    assert r.status_code == 422
    assert len(r.json()["errors"]) == MAX_REPORTED_ERRORS
    assert "and 190 more problems" in r.json()["detail"]
    listed = client.get(f"{API}/missions/{mission['id']}/path-choices").json()
    assert [c["name"] for c in listed] == ["only"]


def _window(spec, name="w2"):
    return {**window_body(spec["windows"][0]), "name": name}


# -- numbers: finite and physically ranged (issue 13, 3 and 4) -----------------------------

EXTREME = [
    ("resolution_m", "1e-320"),
    ("resolution_m", "5e-324"),
    ("resolution_m", "1e999"),
    ("padding_m", "1e300"),
    ("center_s", "1e999"),
    ("shore_s", "1e999"),
    ("shore_s", "-1e999"),
    ("a_max", "1e300"),
    ("b_max", "NaN"),
]


@pytest.mark.parametrize(("field", "literal"), EXTREME)
def test_extreme_numbers_are_refused_in_words_on_post_and_patch(service, field, literal):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    body = json.dumps({**mission_body(channel_spec(), name="other"), field: 1.0})
    body = body.replace(f'"{field}": 1.0', f'"{field}": {literal}')
    headers = {"Content-Type": "application/json"}
    for method, url, content in (
        ("POST", f"{API}/missions", body),
        ("PATCH", base, f'{{"{field}": {literal}}}'),
    ):
        r = client.request(method, url, content=content, headers=headers)
        assert r.status_code == 422, (method, r.text)
        detail = r.json()["detail"]
        assert detail.startswith(f"{field} must be a finite number of "), detail
        assert "got" in detail
    assert client.get(base).json()[field] == mission[field]
    assert [m["name"] for m in client.get(f"{API}/missions").json()] == ["channel"]
    r = client.post(f"{base}/solves", json={"method": "fast"})
    assert r.status_code < 500, r.text


def test_window_numbers_are_finite_and_ranged(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    window = _window(channel_spec())
    before = client.get(f"{base}/windows").json()
    cases = [
        (("validity", "start"), "1e999", "validity.start must be a finite number of seconds"),
        (("validity", "end"), "86400", "validity.end must be a finite number of seconds"),
        (("flow", "depth"), "1e-400", "flow.synthetic.depth must be a finite number of metres"),
        (("flow", "discharge"), "1e999", "flow.synthetic.discharge must be a finite number"),
        (("flow", "tidal_amplitude"), "-1", "flow.synthetic.tidal_amplitude must be"),
    ]
    for (outer, inner), literal, words in cases:
        body = json.loads(json.dumps(window))
        body[outer][inner] = "@@"
        content = json.dumps(body).replace('"@@"', literal)
        r = client.post(f"{base}/windows", content=content,
                        headers={"Content-Type": "application/json"})  # fmt: skip
        assert r.status_code == 422 and words in r.json()["detail"], r.text
    assert client.get(f"{base}/windows").json() == before


def test_every_number_in_every_request_schema_is_finite_and_bounded(service):
    """Each number property of each request body (nested ones included) and each number
    query parameter has a lower and an upper bound in the OpenAPI schema."""
    schema = service.client.get(f"{API}/openapi.json").json()
    components = schema["components"]["schemas"]
    unbounded = []

    def walk(node, where, seen):
        if "$ref" in node:
            name = node["$ref"].rsplit("/", 1)[-1]
            if name not in seen:
                walk(components[name], name, seen | {name})
            return
        for key in ("anyOf", "oneOf", "allOf", "prefixItems"):
            for i, option in enumerate(node.get(key, [])):
                walk(option, f"{where}[{i}]", seen)
        if "items" in node and isinstance(node["items"], dict):
            walk(node["items"], f"{where}[]", seen)
        for name, sub in node.get("properties", {}).items():
            walk(sub, f"{where}.{name}", seen)
        if isinstance(node.get("additionalProperties"), dict):
            walk(node["additionalProperties"], f"{where}{{}}", seen)
        if node.get("type") == "number":
            low = "minimum" in node or "exclusiveMinimum" in node
            high = "maximum" in node or "exclusiveMaximum" in node
            if not (low and high):
                unbounded.append(where)

    for path, item in schema["paths"].items():
        for method, operation in item.items():
            if method not in ("post", "put", "patch", "get", "delete"):
                continue
            for parameter in operation.get("parameters", []):
                walk(parameter.get("schema", {}), f"{method} {path} ?{parameter['name']}", set())
            content = operation.get("requestBody", {}).get("content", {})
            if "application/json" in content and "$ref" in str(content["application/json"]):
                walk(content["application/json"]["schema"], f"{method} {path}", set())
    assert unbounded == []


# -- names addressed in URL paths (issue 13, 5) --------------------------------------------

UNADDRESSABLE = [
    ".",
    "..",
    "a/b",
    "a\\b",
    "x\u0085y",
    "a\u200bb",
    "\ufeffmain",
    "tab\u2028",
    " main",
]


@pytest.mark.parametrize("name", UNADDRESSABLE)
def test_unaddressable_names_are_refused(service, name):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    choice = {"name": name, "shore": ["R1"], "center": ["C"]}
    for url, body in (
        (f"{base}/path-choices", choice),
        (f"{base}/windows", _window(channel_spec(), name)),
    ):
        r = client.post(url, json=body)
        assert r.status_code == 422, (url, r.text)
        assert r.json()["detail"].startswith("name: a name cannot"), r.text
    r = client.put(f"{base}/path-choices/only", json=choice)
    assert r.status_code == 422
    assert [c["name"] for c in client.get(f"{base}/path-choices").json()] == ["only"]
    assert len(client.get(f"{base}/windows").json()) == 1


def test_names_are_stored_and_found_in_nfc(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    decomposed, composed = "rive\u0301", "riv\u00e9"
    r = client.post(
        f"{base}/path-choices", json={"name": decomposed, "shore": ["R1"], "center": ["C"]}
    )
    assert r.status_code == 201 and r.json()["name"] == composed
    r = client.post(
        f"{base}/path-choices", json={"name": composed, "shore": ["R1"], "center": ["C"]}
    )
    assert r.status_code == 409
    assert client.get(f"{base}/path-choices").json()[-1]["name"] == composed
    r = client.delete(f"{base}/path-choices/{decomposed}")
    assert r.status_code == 204
    assert [c["name"] for c in client.get(f"{base}/path-choices").json()] == ["only"]


def test_unsafe_methods_on_unknown_paths_are_not_redirected(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    client.post(f"{base}/path-choices", json={"name": "side", "shore": ["R1"], "center": ["C"]})
    for method in ("DELETE", "PUT", "PATCH", "POST"):
        for url in (f"{base}/path-choices/side/", f"{base}/", f"{API}/missions/"):
            r = client.request(method, url, follow_redirects=False)
            assert r.status_code in (404, 405), (method, url, r.status_code)
            assert "location" not in r.headers
    assert client.get(base).status_code == 200
    assert [c["name"] for c in client.get(f"{base}/path-choices").json()] == ["only", "side"]


# -- links the service hands out (issue 13, 7) ---------------------------------------------


@pytest.mark.parametrize("public_url", ["", "https://river.example/driftnav/"])
def test_policy_urls_never_come_from_the_host_header(service_factory, public_url):
    service = service_factory(public_url=public_url)
    client = service.as_("planner")
    mission = create_channel_mission(client)
    r = client.post(f"{API}/missions/{mission['id']}/solves", json={"method": "fast"})
    assert r.status_code < 300, r.text
    job = wait_for_jobs(client, [j["id"] for j in r.json()["jobs"]], timeout=240)[0]
    assert job["status"] == "successful", job
    pid = job["policy_id"]
    r = client.get(f"{API}/policies/{pid}", headers={"Host": "evil.example"})
    url = r.json()["url"]
    assert "evil.example" not in url and "testserver" not in url
    assert url == f"{public_url.rstrip('/')}{API}/policies/{pid}/file"
    drifter = client.post(
        f"{API}/drifters", json={"name": "d1", "mission_id": mission["id"], "path_choice": "only"}
    ).json()
    device = {"Authorization": f"Bearer {drifter['token']}", "Host": "evil.example"}
    manifest = service.client.get(f"{API}/drifters/{drifter['id']}/manifest", headers=device)
    assert manifest.status_code == 200, manifest.text
    assert [e["url"] for e in manifest.json()["policies"]] == [url]
    if not public_url:  # a relative link resolves against the server the client talks to
        assert client.get(url).status_code == 200


# -- telemetry from real clients, answers in the product's words (issue 13, 8) -------------

UBLOX = Path(__file__).resolve().parents[1] / "telemetry" / "samples" / "ublox_m8.nmea"


def _drifter(client, mission) -> dict:
    body = {"name": "phone-1", "mission_id": mission["id"], "path_choice": "only"}
    r = client.post(f"{API}/drifters", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def test_a_ublox_log_with_noise_first_is_stored_as_nmea(service):
    client = service.as_("planner")
    drifter = _drifter(client, create_channel_mission(client))
    lines = UBLOX.read_bytes().split(b"\n")
    first = next(
        i for i, line in enumerate(lines) if line.startswith(b"$GNRMC,") and b",A," in line
    )
    body = bytes.fromhex("b56201075c00") + b"\n".join(lines[first:])
    r = service.client.post(
        f"{API}/telemetry",
        content=body,
        headers={"Authorization": f"Bearer {drifter['token']}", "Content-Type": "text/plain"},
    )
    assert r.status_code == 200, r.text
    assert r.headers["X-Driftnav-Format"] == "nmea"
    ok, accepted, *_ = r.text.splitlines()[0].split()
    assert ok == "OK" and int(accepted) >= 1, r.text


def test_the_osmand_query_form_refuses_mock_locations(service):
    client = service.as_("planner")
    drifter = _drifter(client, create_channel_mission(client))
    service.client.headers.pop("Authorization", None)
    query = {"id": drifter["token"], "lat": "38.24", "lon": "-121.52", "mock": "true",
             "timestamp": str(int(time.time()) - 60)}  # fmt: skip
    r = service.client.get(f"{API}/telemetry/osmand", params=query)
    assert r.status_code == 200, r.text
    assert [x["status"] for x in r.json()["results"]] == ["rejected"]
    assert "mock (simulated) location" in r.json()["results"][0]["reason"]


def test_an_unexpected_500_carries_the_security_headers(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, seed_demo=False))

    @app.get(f"{API}/fault-for-the-test")
    def fault() -> None:
        raise RuntimeError("a bug")

    with TestClient(app, raise_server_exceptions=False) as client:
        r = client.get(f"{API}/fault-for-the-test")
    assert r.status_code == 500
    assert r.headers["X-Content-Type-Options"] == "nosniff"
    assert r.headers["X-Frame-Options"] == "DENY"
    assert r.headers["Content-Security-Policy"] == "default-src 'none'; frame-ancestors 'none'"
    assert r.headers["Cache-Control"] == "no-store"
    assert "a bug" not in r.text and "RuntimeError" not in r.text
    assert r.json()["detail"].startswith("the server failed on this request")


@pytest.mark.parametrize(
    "content",
    [
        b"\x89HDF\r\n\x1a\n" + b"\x07" * 4000,  # an HDF5 signature, a bad superblock
        b"CDF\x01" + b"\xff" * 200,  # classic NetCDF, garbage header
    ],
)
def test_unreadable_netcdf_is_refused_in_the_products_words(service, content):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    r = client.post(
        f"{API}/missions/{mission['id']}/flow-files",
        files={"file": ("river.nc", content, "application/x-netcdf")},
    )
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail.startswith("'river.nc' is damaged or not a NetCDF file"), detail
    for internal in ("Error", "superblock", "h5py", "errno", "Errno", "0x"):
        assert internal not in detail, detail
