"""Helpers for the service tests: a small mission posted through the API, job polling."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from fastapi.testclient import TestClient

from app.api.app import create_app
from app.core.spec import scenario_spec
from app.db import make_engine, make_sessionmaker, upgrade
from app.services.tokens import create_token
from app.settings import Settings
from tests.support.missions import channel_scenario

POSTGRES_ENV = "DRIFTNAV_TEST_POSTGRES_URL"
DASK_ENV = "DRIFTNAV_TEST_DASK_SCHEDULER"

TERMINAL = ("successful", "failed", "dismissed")
ROLES = ("viewer", "planner", "admin")


def make_settings(database_url: str, data_dir, **overrides) -> Settings:
    values = {
        "database_url": database_url,
        "data_dir": data_dir,
        "seed_demo": False,
        "job_poll_s": 0.05,
        "workers": 1,
        **overrides,
    }
    return Settings(**values)


@dataclass
class Service:
    """A running app (lifespan started) with one token per role."""

    client: TestClient
    settings: Settings
    tokens: dict[str, str]
    running: bool = True

    def stop(self) -> None:
        """Shut the app down as a server stop would (dispatcher and workers included)."""
        if self.running:
            self.running = False
            self.client.__exit__(None, None, None)

    def auth(self, role: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.tokens[role]}"}

    def as_(self, role: str) -> TestClient:
        """The client with ``role``'s token on every request."""
        self.client.headers["Authorization"] = f"Bearer {self.tokens[role]}"
        return self.client


def add_tokens(url: str, migrations_dir) -> dict[str, str]:
    """Migrate ``url`` and add a token per role, for a server started on it afterwards."""
    upgrade(url, migrations_dir)
    engine = make_engine(url)
    with make_sessionmaker(engine).begin() as session:
        tokens = role_tokens(session)
    engine.dispose()
    return tokens


def role_tokens(session) -> dict[str, str]:
    """A new token for each role (named after it), added to ``session``: role → secret."""
    return {role: create_token(session, role, role)[1] for role in ROLES}


def start_service(database_url: str, data_dir, **overrides) -> Service:
    """A started app (its lifespan entered, so its database migrated) on ``database_url``,
    with a token per role made through the app's own sessions."""
    settings = make_settings(database_url, data_dir, **overrides)
    client = TestClient(create_app(settings))
    client.__enter__()
    with client.app.state.runtime.sessions.begin() as session:
        tokens = role_tokens(session)
    return Service(client, settings, tokens)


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
