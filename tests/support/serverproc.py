"""A real ``driftnav serve --local-admin`` in a subprocess, for the end-to-end and fault tests.

It runs on a free loopback port with its own data directory, in its own process group (so a
kill takes its worker processes too), on SQLite in the data directory unless ``env`` names a
``DRIFTNAV_DATABASE_URL``. The database, Dask, host and port settings of the test run's own
environment are never inherited.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

from app.emulator import emulate

__all__ = ["API", "ROOT", "BackgroundFleet", "Server", "free_port"]

ROOT = Path(__file__).resolve().parents[2]
API = "/api/v1"
QUIET = {"DRIFTNAV_DATABASE_URL", "DRIFTNAV_DASK_SCHEDULER", "DRIFTNAV_PORT", "DRIFTNAV_HOST"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``driftnav serve --local-admin`` on ``data_dir``; ``env`` adds or overrides settings."""

    def __init__(self, data_dir: Path, *, env: dict[str, str] | None = None) -> None:
        self.data_dir, self.port = data_dir, free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {"DRIFTNAV_DERIVE_INTERVAL_S": "0.5", **(env or {})}
        self.proc: subprocess.Popen | None = None
        self.log = data_dir.parent / "server.log"

    def start(self) -> None:
        env = {k: v for k, v in os.environ.items() if k not in QUIET}
        env |= {"DRIFTNAV_DATA_DIR": str(self.data_dir), "DRIFTNAV_PORT": str(self.port),
                **self.env}  # fmt: skip
        with self.log.open("ab") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "app.cli", "serve", "--local-admin"],
                env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
            )  # fmt: skip
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, self.log.read_text()[-3000:]
            try:
                if httpx.get(f"{self.url}{API}/health", timeout=2).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise AssertionError("the server did not become healthy in 60 s")

    @property
    def token(self) -> str:
        return (self.data_dir / "local-admin.token").read_text().strip()

    def get(self, path: str, **params):
        headers = {"Authorization": f"Bearer {self.token}"}
        response = httpx.get(f"{self.url}{API}{path}", headers=headers, params=params, timeout=30)
        response.raise_for_status()
        return response.json()

    def wait_for_demo(self, timeout: float = 240.0) -> None:
        """Until the demo's 8 solves succeeded (a generous wait on a busy machine, not a
        limit); fails at once if one failed."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            jobs = self.get("/jobs")
            assert not any(j["status"] == "failed" for j in jobs), jobs
            if len(jobs) == 8 and all(j["status"] == "successful" for j in jobs):
                return
            time.sleep(0.5)
        raise AssertionError(f"the demo was not solved: {[j['status'] for j in jobs]}")

    def kill(self) -> None:
        """SIGKILL, as a power cut would: requests in flight get no answer."""
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def stop(self) -> None:
        if self.proc is None or self.proc.poll() is not None:
            return
        os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.kill()


class BackgroundFleet(threading.Thread):
    """``emulate(options)`` on a thread of its own, so a test can break the server while the
    fleet runs; :meth:`report` waits for it and re-raises what it raised."""

    def __init__(self, options) -> None:
        super().__init__(daemon=True)
        self.options = options
        self.outcome = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.outcome = emulate(self.options, log=lambda _: None)
        except BaseException as error:  # re-raised in the test's thread
            self.error = error

    def report(self, timeout: float = 120):
        self.join(timeout=timeout)
        assert not self.is_alive(), "the emulator did not finish"
        if self.error is not None:
            raise self.error
        return self.outcome
