"""Helpers for the service tests: a small mission posted through the API, job polling."""

from __future__ import annotations

import time
from typing import Any

from missions import channel_scenario

from app.core.spec import scenario_spec

TERMINAL = ("successful", "failed", "dismissed")


def channel_spec(**kwargs) -> dict[str, Any]:
    """The 120 m straight channel of the core tests, as mission/choices/windows specs."""
    return scenario_spec(channel_scenario(**kwargs))


def mission_body(spec: dict[str, Any], **changes) -> dict[str, Any]:
    body = {k: v for k, v in spec["mission"].items() if k != "regions"}
    body.update(changes)
    return body


def window_body(window: dict[str, Any]) -> dict[str, Any]:
    return {"name": window["name"], "validity": window["validity"], "flow": window["flow"]}


def create_channel_mission(client, name: str = "channel", **kwargs) -> dict[str, Any]:
    """Post the channel mission with its regions, path choices and first window; returns
    the mission JSON."""
    spec = channel_spec(**kwargs)
    r = client.post("/api/v1/missions", json=mission_body(spec, name=name))
    assert r.status_code == 201, r.text
    mission = r.json()
    base = f"/api/v1/missions/{mission['id']}"
    r = client.put(f"{base}/regions", json=spec["mission"]["regions"])
    assert r.status_code == 200, r.text
    for choice in spec["choices"]:
        r = client.post(f"{base}/path-choices", json=choice)
        assert r.status_code == 201, r.text
    r = client.post(f"{base}/windows", json=window_body(spec["windows"][0]))
    assert r.status_code == 201, r.text
    return mission


def wait_for_jobs(client, job_ids, *, timeout: float = 120.0, until=TERMINAL) -> list[dict]:
    """Poll until every job is in one of ``until``; fails with their states on timeout."""
    deadline = time.monotonic() + timeout
    while True:
        jobs = [client.get(f"/api/v1/jobs/{i}").json() for i in job_ids]
        if all(j["status"] in until for j in jobs):
            return jobs
        if time.monotonic() > deadline:
            states = [(j["id"], j["status"], j["progress"], j["error"]) for j in jobs]
            raise AssertionError(f"jobs not {until} after {timeout} s: {states}")
        time.sleep(0.05)
