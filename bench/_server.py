"""A real ``driftnav serve --local-admin`` for the service benchmarks (download, ingest).

:class:`Server` starts it on a temporary data directory and a free loopback port, with SQLite
or a new database made on a PostgreSQL server (dropped afterwards), and always stops it again;
:func:`wait_solved` waits for the demo mission's solves; :func:`tree_cpu_s` reads the CPU time
the server and its worker processes used.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import uuid
from collections import Counter
from pathlib import Path

import httpx

__all__ = ["API", "ROOT", "Server", "free_port", "tree_cpu_s", "wait_solved"]

ROOT = Path(__file__).resolve().parent.parent
API = "/api/v1"
CLOCK_TICK = os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    """A loopback port nobody listens on now (the server binds it a moment later)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def tree_cpu_s(pid: int) -> float:
    """User + system CPU seconds of ``pid`` and its live descendants (the embedded workers)."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / CLOCK_TICK
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return total


class Server:
    """``driftnav serve --local-admin`` in a temporary data directory, stopped on exit."""

    def __init__(self, database_url: str | None) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix="driftnav-bench-"))
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.log = self.tmp / "server.log"
        self.server_url = database_url
        self.db_name = None
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> Server:
        try:
            env = {
                **os.environ,
                "DRIFTNAV_DATA_DIR": str(self.tmp / "data"),
                "DRIFTNAV_HOST": "127.0.0.1",
                "DRIFTNAV_PORT": str(self.port),
                "DRIFTNAV_DATABASE_URL": self._database(),
                # The download bench's 100 clients share one operator token where drifters
                # would each have their own (and their own rate limit): lift the per-token
                # limit so the figures are the server's throughput, not the limiter's.
                "DRIFTNAV_RATE_OPERATOR_PER_S": "1000000",
                "DRIFTNAV_RATE_OPERATOR_BURST": "1000000",
            }
            with self.log.open("wb") as log:
                self.proc = subprocess.Popen(
                    [str(ROOT / ".venv/bin/driftnav"), "serve", "--local-admin"],
                    cwd=self.tmp,
                    env=env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
        except BaseException:
            self.__exit__()
            raise
        return self

    def _admin_sql(self, statement: str) -> None:
        """Run ``statement`` outside a transaction on ``--database-url``'s server."""
        from sqlalchemy import create_engine, make_url, text

        admin = create_engine(make_url(self.server_url), isolation_level="AUTOCOMMIT")
        try:
            with admin.connect() as c:
                c.execute(text(statement))
        finally:
            admin.dispose()

    def _database(self) -> str:
        """SQLite in the data directory, or a new database on ``--database-url``'s server."""
        if not self.server_url:
            return ""
        from sqlalchemy import make_url

        name = f"driftnav_bench_{uuid.uuid4().hex[:12]}"
        self._admin_sql(f'CREATE DATABASE "{name}"')
        self.db_name = name
        return make_url(self.server_url).set(database=name).render_as_string(hide_password=False)

    def __exit__(self, *_exc) -> None:
        try:
            if self.proc is not None and self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(self.proc.pid, signal.SIGKILL)  # the server and its workers
                    self.proc.wait()
            if self.db_name:
                self._admin_sql(f'DROP DATABASE IF EXISTS "{self.db_name}" WITH (FORCE)')
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def tail(self, lines: int = 30) -> str:
        text = self.log.read_text(errors="replace") if self.log.exists() else ""
        return "\n".join(text.splitlines()[-lines:])

    def errors(self) -> Counter:
        """The exception line of each traceback in the server's log, counted."""
        found, lines = Counter(), self.tail(10**7).splitlines()
        for i, line in enumerate(lines):
            if line.startswith("Traceback"):
                rest = (x for x in lines[i + 1 :] if x and not x[0].isspace())
                found[next(rest, "?")[:300]] += 1
        return found

    def wait_ready(self, timeout: float) -> str:
        """Wait for /health, then for the token file; returns the admin token."""
        deadline = time.monotonic() + timeout
        token_file = self.tmp / "data" / "local-admin.token"
        with httpx.Client(base_url=self.base, timeout=5) as client:
            while True:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"server exited ({self.proc.returncode}):\n{self.tail()}")
                try:
                    if client.get(f"{API}/health").status_code == 200 and token_file.is_file():
                        return token_file.read_text().strip()
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(f"server not healthy after {timeout} s:\n{self.tail()}")
                time.sleep(0.2)


def wait_solved(client: httpx.Client, timeout: float) -> None:
    """Wait until every job (the demo's solves) is successful; raise if one failed."""
    deadline = time.monotonic() + timeout
    while True:
        jobs = client.get(f"{API}/jobs").raise_for_status().json()
        bad = [j for j in jobs if j["status"] in ("failed", "dismissed")]
        if bad:
            raise RuntimeError(f"demo jobs did not succeed: {bad}")
        if jobs and all(j["status"] == "successful" for j in jobs):
            return
        if time.monotonic() > deadline:
            states = [(j["id"], j["status"], j["progress"]) for j in jobs]
            raise RuntimeError(f"demo jobs not done after {timeout} s: {states}")
        time.sleep(0.5)
