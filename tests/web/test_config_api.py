"""GET /api/v1/config: public, and only what is no secret (the page reads it before login)."""

from __future__ import annotations

import app

API = "/api/v1"


def test_config_is_public_and_reflects_the_settings(service_factory, tmp_path):
    tiles = "https://{s}.tile.openstreetmap.org/{z}/{x}/{y}.png"
    service = service_factory(
        tile_url=tiles, stale_after_s=120.0, max_cells=250_000, max_upload_bytes=2**20,
        sim_max_drifters=40, sim_max_duration_s=3600.0, flow_max_arrows=500,
    )  # fmt: skip
    client = service.client
    for headers in ({}, {"Authorization": "Bearer not-a-token"}, service.auth("viewer")):
        client.headers.pop("Authorization", None)
        r = client.get(f"{API}/config", headers=headers)
        assert r.status_code == 200, r.text
        assert r.json() == {
            "version": app.__version__,
            "tile_url": tiles,
            "stale_after_s": 120.0,
            "max_cells": 250_000,
            "max_body_bytes": service.settings.max_body_bytes,
            "max_upload_bytes": 2**20,
            "max_flow_arrows": 500,
            "max_sim_drifters": 40,
            "max_sim_duration_s": 3600.0,
        }
        assert "WWW-Authenticate" not in r.headers


def test_config_reveals_nothing_secret(service):
    r = service.client.get(f"{API}/config")
    assert r.json()["tile_url"] == ""  # default: no base map
    text = r.text
    settings = service.settings
    for secret in (settings.url, str(settings.data_dir), *service.tokens.values()):
        assert secret not in text
    for word in ("database", "dask", "data_dir", "password", "token"):
        assert word not in text.lower()


def test_config_takes_no_parameters_and_no_writes(service):
    client = service.client
    r = client.get(f"{API}/config?tile_url=https://evil.example/{{z}}")
    assert r.status_code == 200 and r.json()["tile_url"] == ""
    for method in ("POST", "PUT", "PATCH", "DELETE"):
        r = client.request(method, f"{API}/config", json={"tile_url": "https://evil.example"})
        assert r.status_code == 405, method
