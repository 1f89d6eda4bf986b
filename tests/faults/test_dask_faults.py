"""Dask faults (issue 7): a worker killed mid-solve, the scheduler killed while solves run.

Each test starts its own cluster (``dask scheduler`` and ``dask worker`` processes on a free
loopback port, each in its own process group) and never touches the shared one of
``.ci/services``. The service runs in this process on SQLite with that cluster as executor.
Solves are of the 120 m test channel at 2 m cells with the default (level-set) solver and its
certificate (about 5 s each on this machine), long enough to kill something while they run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from distributed import Client
from sqlalchemy import func, select

from app.core.policyfile import decode
from app.db.models import Job, Policy
from app.jobs.executors import DaskExecutor
from app.store import sha256_hex
from tests.support.webtools import (
    channel_spec,
    create_channel_mission,
    start_service,
    wait_for_jobs,
    window_body,
)

API = "/api/v1"
DASK = str(Path(sys.executable).with_name("dask"))
RESOLUTION_M = 2.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """A private Dask cluster: one scheduler and single-threaded workers, as .ci/services
    starts them, each ``dask`` command the leader of its own process group."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        self._logs = 0

    def _start(self, *args: str) -> subprocess.Popen:
        self._logs += 1
        log = (self.directory / f"{args[0]}-{self._logs}.log").open("wb")
        env = {**os.environ, "DASK_TEMPORARY_DIRECTORY": str(self.directory / "dask-scratch")}
        return subprocess.Popen(
            [DASK, *args], cwd=self.directory, env=env, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip

    def start_scheduler(self) -> None:
        self.scheduler = self._start(
            "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
            "--dashboard-address", "127.0.0.1:0",
        )  # fmt: skip

    def start_worker(self) -> subprocess.Popen:
        worker = self._start(
            "worker", self.address, "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1",
            "--no-dashboard", "--local-directory", str(self.directory / "worker-space"),
            "--death-timeout", "60",
        )  # fmt: skip
        self.workers.append(worker)
        return worker

    def wait_for_workers(self, n: int, timeout: float = 90) -> None:
        with Client(self.address, timeout=timeout) as client:
            client.wait_for_workers(n, timeout=timeout)

    def worker_of(self, pid: int) -> subprocess.Popen:
        """The ``dask worker`` command whose process group ``pid`` (a worker process that
        its nanny started) belongs to."""
        group = os.getpgid(pid)
        (worker,) = [w for w in self.workers if w.pid == group]
        return worker

    @staticmethod
    def kill(process: subprocess.Popen) -> None:
        """SIGKILL the whole group: the command, its nanny and the worker process."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=10)

    def close(self) -> None:
        for process in [*self.workers, self.scheduler]:
            if process is not None and process.poll() is None:
                self.kill(process)


@pytest.fixture
def cluster(tmp_path):
    cluster = Cluster(tmp_path)
    yield cluster
    cluster.close()


@pytest.fixture
def dask_service(tmp_path, cluster):
    """The service on SQLite, solving on ``cluster`` (started by the test first)."""
    started = []

    def start(**overrides):
        service = start_service(
            f"sqlite:///{tmp_path / 'dask.sqlite3'}", tmp_path / "data",
            dask_scheduler=cluster.address, **overrides,
        )  # fmt: skip
        started.append(service)
        return service

    yield start
    for service in started:
        service.stop()


def _channel_jobs(client, windows: int) -> list[int]:
    """The channel mission at RESOLUTION_M with ``windows`` tidal windows (different
    discharges, so different inputs), all solved: the new job ids."""
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    r = client.patch(base, json={"resolution_m": RESOLUTION_M})
    assert r.status_code == 200, r.text
    window = client.get(f"{base}/windows").json()[0]
    for i in range(1, windows):
        body = window_body(window)
        body["name"] = f"window-{i}"
        body["flow"] = {**body["flow"], "discharge": window["flow"]["discharge"] * (1 + 0.1 * i)}
        r = client.post(f"{base}/windows", json=body)
        assert r.status_code == 201, r.text
    r = client.post(f"{base}/solves", json={})
    assert r.status_code == 202, r.text
    jobs = r.json()["jobs"]
    assert len(jobs) == windows and not any(j["reused"] for j in jobs)
    return [j["id"] for j in jobs]


def _running_on_a_worker(client, job_ids, timeout: float = 120) -> dict[int, int]:
    """Wait until every job runs and has reported progress from a Dask worker process;
    returns job id → that process's pid."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = [client.get(f"{API}/jobs/{i}").json() for i in job_ids]
        assert all(j["status"] in ("accepted", "running") for j in jobs), jobs
        if all(j["status"] == "running" and j["progress"] > 0 for j in jobs):
            pids = {j["id"]: int(j["worker"].rsplit(":", 1)[1]) for j in jobs}
            assert os.getpid() not in pids.values()
            return pids
        time.sleep(0.02)
    raise AssertionError(f"jobs not all running on a worker: {jobs}")


def _check_results(service, jobs: list[dict]) -> None:
    """Every job successful with its own policy, one policy per (window, path choice), each
    download the file its row names."""
    client = service.as_("viewer")
    assert [j["status"] for j in jobs] == ["successful"] * len(jobs), jobs
    assert len({j["policy_id"] for j in jobs}) == len(jobs)
    with service.client.app.state.runtime.sessions() as s:
        assert s.scalar(select(func.count()).select_from(Policy)) == len(jobs)
        keys = s.execute(select(Policy.window_id, Policy.path_choice_id)).all()
        assert len(set(keys)) == len(jobs)
        assert s.scalar(select(func.count()).select_from(Job)) == len(jobs)
    for job in jobs:
        policy = client.get(f"{API}/policies/{job['policy_id']}").json()
        r = client.get(policy["url"])
        assert r.status_code == 200 and sha256_hex(r.content) == policy["sha256"]
        meta = decode(r.content).meta
        assert (meta.window, meta.path_choice) == (policy["window"], policy["path_choice"])


def test_a_worker_killed_mid_solve_the_job_completes_on_the_other(cluster, dask_service):
    cluster.start_scheduler()
    first, second = cluster.start_worker(), cluster.start_worker()
    cluster.wait_for_workers(2)
    service = dask_service()
    client = service.as_("planner")
    assert client.get(f"{API}/health").json()["executor"] == "dask"
    (job_id,) = _channel_jobs(client, 1)

    (pid,) = _running_on_a_worker(client, [job_id]).values()
    victim = cluster.worker_of(pid)
    survivor = second if victim is first else first
    cluster.kill(victim)

    (job,) = wait_for_jobs(client, [job_id], timeout=180)
    _check_results(service, [job])
    # Dask moved the task to the surviving worker itself: the dispatcher saw one run.
    assert job["attempts"] == 1 and job["error"] is None
    assert cluster.worker_of(int(job["worker"].rsplit(":", 1)[1])) is survivor
    assert job["progress"] == 100


def test_the_scheduler_killed_mid_solve_jobs_resume_when_it_returns(cluster, dask_service):
    cluster.start_scheduler()
    cluster.start_worker(), cluster.start_worker()
    cluster.wait_for_workers(2)
    service = dask_service()
    client = service.as_("planner")
    job_ids = _channel_jobs(client, 2)
    _running_on_a_worker(client, job_ids)

    cluster.kill(cluster.scheduler)
    old_workers = list(cluster.workers)
    # The lost runs go back to the queue, and none is claimed while there is no scheduler
    # (each claim would cost an attempt, and its task could not be sent).
    deadline = time.monotonic() + 30
    while not all(client.get(f"{API}/jobs/{i}").json()["status"] == "accepted" for i in job_ids):
        assert time.monotonic() < deadline, "the lost runs were not re-queued"
        time.sleep(0.1)
    time.sleep(2.0)
    down = [client.get(f"{API}/jobs/{i}").json() for i in job_ids]
    assert [(j["status"], j["attempts"]) for j in down] == [("accepted", 1)] * 2, down
    assert all("scheduler-connection-lost" in j["error"] for j in down), down

    # A Dask worker stops when it loses its scheduler (a supervisor, such as the compose
    # file's restart policy, starts it again): new ones join the new scheduler on the port.
    cluster.start_scheduler()
    cluster.start_worker(), cluster.start_worker()
    jobs = wait_for_jobs(client, job_ids, timeout=180)
    _check_results(service, jobs)
    # Each lost run counted as an attempt (bounded); the second ran on a new worker, whose
    # progress reached the service through the new scheduler's event log.
    assert all(j["attempts"] == 2 and j["error"] is None for j in jobs), jobs
    for job in jobs:
        assert cluster.worker_of(int(job["worker"].rsplit(":", 1)[1])) not in old_workers


def test_a_client_that_gave_up_on_the_scheduler_is_replaced(cluster):
    """A scheduler gone for longer than the client's reconnect window (here 2 s; the
    service's is 30 s): the executor offers no capacity meanwhile, connects a new client
    when the scheduler is back, and its solves and progress events flow again."""
    cluster.start_scheduler()
    cluster.start_worker()
    cluster.wait_for_workers(1)
    executor = DaskExecutor(cluster.address, timeout=2.0, probe_s=2.0, retry_s=0.5)
    try:
        assert executor.capacity() == 1
        first = executor.client
        cluster.kill(cluster.scheduler)
        deadline = time.monotonic() + 30  # it reconnects for 2 s, then closes
        while first.status != "closed":
            assert time.monotonic() < deadline, first.status
            assert executor.capacity() == 0
            time.sleep(0.2)
        assert executor.capacity() == 0  # and a new client could not connect
        cluster.start_scheduler()
        cluster.start_worker()
        cluster.wait_for_workers(1)
        deadline = time.monotonic() + 60
        while executor.capacity() == 0:
            assert time.monotonic() < deadline, "the executor never reconnected"
            time.sleep(0.2)
        assert executor.client is not first and executor.client.status == "running"

        spec = channel_spec()
        job = {
            "mission": spec["mission"], "choice": spec["choices"][0],
            "window": spec["windows"][0], "method": "fast", "max_cells": 10**6,
        }  # fmt: skip
        result = executor.submit(7, 1, job, {}).result(timeout=180)
        assert decode(result["policy"]).meta.path_choice == "only"
        events, deadline = [], time.monotonic() + 30
        while ("progress", 7, 100) not in events:
            assert time.monotonic() < deadline, events
            events += executor.events()
            time.sleep(0.05)
        assert next(e for e in events if e[0] == "started")[1] == 7
    finally:
        executor.close()
