"""Hostile and extreme input from token holders (issue 13): bounded work per request, finite
and ranged numbers, addressable names; on SQLite and PostgreSQL.

The work a request causes is counted, not timed: the validation errors the schema produces and
the bytes of the error answer, which must not grow with the input.
"""

import json

import pytest
from webtools import channel_spec, create_channel_mission, mission_body, window_body

from app.api.errors import MAX_REPORTED_ERRORS
from app.api.schemas import MissionIn, SolveRequest, TokenIn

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
