"""A real ``driftnav serve`` under hostile conditions (issue 13): forged client addresses,
and (further down) stopping it with SIGTERM, SIGINT or SIGKILL leaves none of its processes."""

from __future__ import annotations

import httpx
import pytest
from serverproc import API, Server

FORGED = [f"198.51.100.{i}" for i in range(1, 41)]


def _guess_from_forged_addresses(server: Server) -> list[int]:
    codes = []
    with httpx.Client(base_url=server.url, timeout=30) as client:
        for address in FORGED:
            r = client.get(
                f"{API}/missions",
                headers={"Authorization": "Bearer dn_guessed", "X-Forwarded-For": address},
            )
            codes.append(r.status_code)
    return codes


@pytest.mark.parametrize("proxies", ["", "127.0.0.1"])
def test_forwarded_addresses_count_only_from_configured_proxies(tmp_path, proxies):
    """With no proxy configured (the default) a client on 127.0.0.1 naming a new address in
    each request is still one address to the failed-authentication limit; with 127.0.0.1
    configured as the proxy, each forwarded address has a bucket of its own."""
    server = Server(
        tmp_path / "data",
        env={
            "DRIFTNAV_SEED_DEMO": "false",
            "DRIFTNAV_RATE_AUTH_FAILURES_BURST": "5",
            "DRIFTNAV_RATE_AUTH_FAILURES_PER_S": "0.01",
            "DRIFTNAV_TRUSTED_PROXIES": proxies,
        },
    )
    server.start()
    try:
        codes = _guess_from_forged_addresses(server)
    finally:
        server.stop()
    if proxies:
        assert set(codes) == {401}, codes
    else:
        assert codes[:5] == [401] * 5 and set(codes[5:]) == {429}, codes
