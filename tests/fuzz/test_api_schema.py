"""Schemathesis against the service's own OpenAPI schema (issue 7, item 1): no 5xx, no schema
violation.

One real service per module — ``create_app`` served by uvicorn on a loopback port, on SQLite
(the schema and the handlers are the same on PostgreSQL; the database-specific behaviour has its
own tests in tests/web) — with the channel mission of the core tests posted, solved and a drifter
registered on it. Every operation of the schema the app generates (the one it serves at
``/api/v1/openapi.json``, checked equal here) is called with generated valid and invalid
parameters and bodies, with the admin token (the operator routes) or the drifter's device secret
(the telemetry routes), so requests get past authentication. Path parameters are half the time
generated and half the time the id or name of a real record, so the handlers behind the 404s
run too; operations that destroy what they name (DELETE, rotating a device secret) get a fresh
scratch mission, drifter or token for that. Each response must pass schemathesis'
``not_a_server_error``, ``status_code_conformance`` (the code is documented for the operation),
``content_type_conformance`` and ``response_schema_conformance``.

Bounded and reproducible: a fixed seed, schemathesis' examples and coverage phases (schema
examples, boundary values) plus at most 25 fuzzing examples per operation, valid and invalid
data, no example database; the whole file takes one to two minutes on a 2-core machine
(SQLite).

The telemetry routes get the drifter's secret, POST /telemetry the JSON and text bodies its
schema describes, the OsmAnd routes half the time the drifter's own name as the device id;
tests/fuzz/test_decoders_fuzz.py fuzzes the decoders behind them directly. Not covered here:
``GET /stream`` (excluded below: it never ends).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import count

import httpx
import jsonschema_rs
import pytest
import schemathesis
import uvicorn
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from schemathesis.checks import not_a_server_error
from schemathesis.config import SchemathesisConfig
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from app.api.app import API_PREFIX, create_app
from app.api.responses import DEVICE_INGEST
from tests.support.webtools import add_tokens, create_channel_mission, make_settings, wait_for_jobs

SEED = 20261216
MAX_EXAMPLES = 25
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]
# schemathesis 4.32 rewrites a nullable tuple (``anyOf: [{prefixItems: …}, null]``, valid
# OpenAPI 3.1, PolicySample.cell) into draft-4 ``items: [...]`` and then refuses it as an invalid
# 3.1 response schema; this operation's responses are checked against the same schema by a
# Draft 2020-12 validator instead (assert_conforms).
OWN_SCHEMA_CHECK = {"sample_policy"}
OSMAND = {"osmand_query", "osmand_post"}
# Operations that destroy or replace what their path names get a scratch record of their own.
SCRATCH_OPERATIONS = {"rotate_drifter_token"}


def _schema() -> schemathesis.schemas.BaseSchema:
    """The schema the app generates (no database or lifespan needed to build it)."""
    app = create_app(make_settings("sqlite://", "/nonexistent"))
    config = SchemathesisConfig.from_dict(
        {"seed": SEED, "generation": {"max-examples": MAX_EXAMPLES}}
    )
    return schemathesis.openapi.from_dict(app.openapi(), config=config)


SCHEMA = _schema().exclude(
    # Server-sent events: the response never ends, so there is nothing to validate but its
    # headers; tests/web/test_telemetry_api.py covers the stream.
    operation_id="stream_fleet",
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class World:
    """The running service and the real records path parameters may name."""

    base: str
    admin: dict[str, str]
    device: dict[str, str]
    values: dict[str, list]
    token_ids: set[int]
    http: httpx.Client
    scratch: count = field(default_factory=count)

    def protects(self, parameters: dict[str, object]) -> bool:
        """Whether ``parameters`` name one of the shared records (or the tokens in use)."""
        return any(
            value in self.values.get(name, []) or (name == "token_id" and value in self.token_ids)
            for name, value in parameters.items()
        )

    def scratch_values(self, operation_id: str, parameters: dict[str, object]) -> dict[str, object]:
        """``parameters`` naming a new mission (with its windows and path choices), drifter and
        token, made to be destroyed."""
        n = next(self.scratch)
        mission = create_channel_mission(self.http, name=f"scratch-{n}")
        r = self.http.post(
            "/api/v1/drifters",
            json={"name": f"scratch-{n}", "mission_id": mission["id"], "path_choice": "only"},
        )
        assert r.status_code == 201, r.text
        token = self.http.post("/api/v1/tokens", json={"name": f"scratch-{n}", "role": "viewer"})
        assert token.status_code == 201, token.text
        name = "only" if "path_choice" in operation_id else "window"
        windows = self.http.get(f"/api/v1/missions/{mission['id']}/windows").json()
        scratch = {
            "mission_id": mission["id"],
            "drifter_id": r.json()["id"],
            "token_id": token.json()["id"],
            "name": name if name == "only" else windows[0]["name"],
        }
        return {name: scratch[name] for name in parameters if name in scratch}


class _Server(uvicorn.Server):
    def install_signal_handlers(self) -> None:  # run in a thread: leave signals alone
        pass


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Iterator[World]:
    directory = tmp_path_factory.mktemp("schemathesis")
    url = f"sqlite:///{directory / 'test.sqlite3'}"
    # The rate limits have their own tests (tests/web/test_security.py); here every request
    # comes from one address and three tokens, and a limit reached would turn the rest of the
    # run into 429s.
    service_settings = make_settings(
        url,
        directory / "data",
        rate_operator_burst=1_000_000,
        rate_device_burst=1_000_000,
        rate_auth_failures_burst=1_000_000,
    )
    tokens = add_tokens(url, service_settings.migrations_dir)
    port = _free_port()
    server = _Server(
        uvicorn.Config(
            create_app(service_settings), host="127.0.0.1", port=port, log_level="warning"
        )
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    admin = {"Authorization": f"Bearer {tokens['admin']}"}
    http = httpx.Client(base_url=base, headers=admin, timeout=60)
    try:
        deadline = time.monotonic() + 60
        while not server.started:
            assert thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
            time.sleep(0.05)
        yield _populate(base, admin, http)
    finally:
        http.close()
        server.should_exit = True
        thread.join(timeout=60)


def _populate(base: str, admin: dict[str, str], http: httpx.Client) -> World:
    mission = create_channel_mission(http)
    m = mission["id"]
    r = http.post(f"/api/v1/missions/{m}/solves", json={})
    assert r.status_code == 202, r.text
    jobs = wait_for_jobs(http, [j["id"] for j in r.json()["jobs"]], timeout=180)
    assert {j["status"] for j in jobs} == {"successful"}, jobs
    r = http.post("/api/v1/drifters", json={"name": "d1", "mission_id": m, "path_choice": "only"})
    assert r.status_code == 201, r.text
    drifter = r.json()
    policies = http.get(f"/api/v1/missions/{m}/policies").json()
    windows = http.get(f"/api/v1/missions/{m}/windows").json()
    tokens = http.get("/api/v1/tokens").json()
    events = http.get("/api/v1/events").json()
    return World(
        base=base,
        admin=admin,
        device={"Authorization": f"Bearer {drifter['token']}"},
        values={
            "mission_id": [m],
            "policy_id": [p["id"] for p in policies],
            "job_id": [j["id"] for j in jobs],
            "drifter_id": [drifter["id"]],
            "name": ["only", *(w["name"] for w in windows)],
            "event_id": [e["id"] for e in events] or [1],
            "token_id": [t["id"] for t in tokens if t["role"] != "admin"],
        },
        token_ids={t["id"] for t in tokens},
        http=http,
    )


def test_the_schema_is_the_one_the_service_serves(world):
    served = httpx.get(f"{world.base}{API_PREFIX}/openapi.json").json()
    assert served == SCHEMA.raw_schema


@pytest.mark.parametrize(
    "method, path, body",
    [
        ("GET", "/api/v1/missions/143829063010400774194724864", None),
        ("GET", "/api/v1/missions/-143829063010400774194724864/windows", None),
        ("DELETE", "/api/v1/tokens/771074357403281732403200000", None),
        ("GET", f"/api/v1/fleet?mission_id={2**31}", None),
        ("POST", "/api/v1/drifters", {"name": "x", "mission_id": 2**63, "path_choice": "only"}),
    ],
)
def test_ids_beyond_32_bits_are_refused_not_a_server_error(world, method, path, body):
    """Found by the run below: on SQLite these were 500s (OverflowError binding the id)."""
    r = world.http.request(method, path, json=body)
    assert r.status_code == 422, r.text
    assert "less than or equal to" in r.text or "greater than or equal to" in r.text


def test_unknown_ids_in_range_are_still_404(world):
    for path in ("/api/v1/missions/0", "/api/v1/missions/-1", f"/api/v1/missions/{2**31 - 1}"):
        assert world.http.get(path).status_code == 404, path


@SCHEMA.parametrize()
@SCHEMA.given(data=st.data())
@settings(
    max_examples=MAX_EXAMPLES,
    deadline=None,
    database=None,  # reproducible: no replay of examples saved by earlier runs
    suppress_health_check=list(HealthCheck),
)
def test_api(case, data, world):
    operation_id = case.operation.definition.raw.get("operationId")
    destroys = case.method.upper() == "DELETE" or operation_id in SCRATCH_OPERATIONS
    real = case.path_parameters and data.draw(st.booleans(), label="real records")
    if destroys and (real or world.protects(case.path_parameters)):
        # Never the records the other operations use (a generated id may well be one of them).
        case.path_parameters.update(world.scratch_values(operation_id, case.path_parameters))
    elif real:
        for name in case.path_parameters:
            if world.values.get(name):
                case.path_parameters[name] = data.draw(
                    st.sampled_from(world.values[name]), label=name
                )
    if operation_id in OSMAND and data.draw(st.booleans(), label="own device id"):
        # The device id of an authenticated OsmAnd request is the drifter's name.
        case.query = {**(case.query or {}), "id": "d1"}
        case.query.pop("deviceid", None)
    headers = world.device if operation_id in DEVICE_INGEST else world.admin
    if operation_id not in OWN_SCHEMA_CHECK:
        case.call_and_validate(base_url=world.base, headers=headers, checks=CHECKS)
        return
    response = case.call(base_url=world.base, headers=headers)
    checks = [check for check in CHECKS if check is not response_schema_conformance]
    case.validate_response(response, checks=checks, headers=headers)
    assert_conforms(response.status_code, response.json())


def assert_conforms(status: int, body: object) -> None:
    """``body`` valid against the schema documented for ``status`` of GET …/sample, checked
    with a Draft 2020-12 validator over the whole document (so ``$ref`` resolves)."""
    operation = SCHEMA.raw_schema["paths"]["/api/v1/policies/{policy_id}/sample"]["get"]
    content = operation["responses"][str(status)]["content"]["application/json"]
    document = {**SCHEMA.raw_schema, **content["schema"]}
    errors = [str(e) for e in jsonschema_rs.Draft202012Validator(document).iter_errors(body)]
    assert not errors, errors
