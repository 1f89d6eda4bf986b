"""A real ``driftnav serve`` under hostile conditions (issue 13): forged client addresses,
and (further down) stopping it with SIGTERM, SIGINT or SIGKILL leaves none of its processes."""

from __future__ import annotations

import contextlib
import os
import signal
import time

import httpx
import psutil
import pytest

from app.jobs.executors import WORKER_NICENESS
from tests.support.serverproc import API, Server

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


def _wait(condition, timeout: float, what: str):
    """Poll ``condition`` until it returns something truthy; fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"not within {timeout:.0f} s: {what}")


def _workers(serve: psutil.Process, children: list[psutil.Process]) -> list[psutil.Process]:
    """The embedded pool's workers: the children of the server's forkserver (forks of it,
    they share its command line)."""
    try:
        forkservers = {
            c.pid
            for c in children
            if c.ppid() == serve.pid and "forkserver" in " ".join(c.cmdline())
        }
        return [c for c in children if c.ppid() in forkservers]
    except psutil.NoSuchProcess:  # one ended while listed: look again
        return []


def _alive(processes: list[psutil.Process]) -> list[str]:
    left = []
    for process in processes:
        try:
            if process.status() != psutil.STATUS_ZOMBIE:
                left.append(f"{process.pid} {' '.join(process.cmdline())[:120]}")
        except psutil.NoSuchProcess:
            pass
    return left


@pytest.mark.parametrize("stop", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_no_process_outlives_a_stopped_server(tmp_path, stop):
    """``driftnav serve`` busy solving the demo (its embedded worker and the multiprocessing
    resource tracker running) is stopped with ``stop``, sent to the server process alone: on
    SIGTERM/SIGINT it stops its pool, on SIGKILL the worker notices its parent is gone and
    the tracker its last client; none of its child processes is left. While it solves, the
    worker runs below the API's priority (WORKER_NICENESS), so requests come first."""
    server = Server(tmp_path / "data", env={"DRIFTNAV_SEED_DEMO": "true"})
    server.start()
    try:
        serve = psutil.Process(server.proc.pid)

        def solving():
            running = [j for j in server.get("/jobs") if j["status"] == "running"]
            children = serve.children(recursive=True)
            return (
                running and len(_workers(serve, children)) >= 1 and len(children) >= 3 and children
            )

        # The forkserver, its worker and the resource tracker.
        children = _wait(solving, 120, "a solve running in an embedded worker")
        workers = _workers(serve, children)
        # The job counts as running once claimed: the worker may still be starting up.
        reniced = min(serve.nice() + WORKER_NICENESS, 19)
        _wait(lambda: {w.nice() for w in workers} == {reniced}, 60, "the worker reniced")
        os.kill(serve.pid, stop)
        _wait(lambda: server.proc.poll() is not None, 60, f"the server ending on {stop.name}")
        _wait(lambda: not _alive(children), 30, f"its children ending: {_alive(children)}")
    finally:  # whatever a failing run left, so that it does not leak into the next test
        server.kill()
        for child in locals().get("children") or []:
            with contextlib.suppress(psutil.NoSuchProcess):
                child.kill()
