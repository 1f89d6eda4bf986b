"""The durable job queue: worker death, server restarts, bounded retries, Dask, demo seeding."""

import os
import signal
import time

import pytest
from sqlalchemy import func, select

from app.core.policyfile import decode
from app.db import make_engine, make_sessionmaker
from app.db.models import Policy, utcnow
from app.services.missions import get_mission
from app.services.solves import enqueue_solves
from tests.support.webtools import DASK_ENV, create_channel_mission, start_service, wait_for_jobs

API = "/api/v1"


def _solve(client, mission_id, **body):
    r = client.post(f"{API}/missions/{mission_id}/solves", json=body)
    assert r.status_code == 202, r.text
    return [j["id"] for j in r.json()["jobs"]]


def _kill_worker_mid_solve(client, job_id):
    """SIGKILL the process solving ``job_id`` once it reports progress; returns its pid."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        job = client.get(f"{API}/jobs/{job_id}").json()
        assert job["status"] in ("accepted", "running"), job
        if job["status"] == "running" and job["progress"] > 0 and job["worker"]:
            pid = int(job["worker"].rsplit(":", 1)[1])
            assert pid != os.getpid()
            os.kill(pid, signal.SIGKILL)
            return pid
        time.sleep(0.01)
    raise AssertionError("the job never reported progress")


def test_killed_worker_job_is_rerun(service):
    client = service.as_("planner")
    # 2 m cells make a solve last long enough (~1 s quiet, each attempt) to be caught mid-way:
    # the job reports progress from the first steps of its V_shore solve.
    mission = create_channel_mission(client)
    client.patch(f"{API}/missions/{mission['id']}", json={"resolution_m": 2.0})
    (job_id,) = _solve(client, mission["id"])
    pid = _kill_worker_mid_solve(client, job_id)
    (job,) = wait_for_jobs(client, [job_id])
    assert job["status"] == "successful", job
    assert job["attempts"] == 2
    assert job["worker"] and int(job["worker"].rsplit(":", 1)[1]) != pid
    policy = client.get(f"{API}/policies/{job['policy_id']}").json()
    data = client.get(policy["url"]).content
    assert decode(data).meta.path_choice == "only"


def test_retries_are_bounded(service_factory):
    service = service_factory(job_max_attempts=1)
    client = service.as_("planner")
    mission = create_channel_mission(client)
    client.patch(f"{API}/missions/{mission['id']}", json={"resolution_m": 2.0})
    (job_id,) = _solve(client, mission["id"])
    _kill_worker_mid_solve(client, job_id)
    (job,) = wait_for_jobs(client, [job_id])
    assert job["status"] == "failed"
    assert job["error"].startswith("gave up after 1 attempts")
    assert "BrokenProcessPool" in job["error"]
    assert job["policy_id"] is None


def test_restart_resumes_queued_and_orphaned_jobs(service_factory):
    first = service_factory(job_lease_s=1.0)
    client = first.as_("planner")
    mission_id = create_channel_mission(client)["id"]
    first.stop()

    # While no server runs: two queued jobs, and one "running" job of a dead server.
    engine = make_engine(first.settings.url)
    sessions = make_sessionmaker(engine)
    with sessions.begin() as s:
        mission = get_mission(s, mission_id)
        jobs = enqueue_solves(
            s, mission, mission.windows, mission.path_choices, method="fast",
            max_attempts=3, max_cells=10**6, store=None,
        )  # fmt: skip
        levelset = enqueue_solves(
            s, mission, mission.windows, mission.path_choices, method="levelset",
            max_attempts=3, max_cells=10**6, store=None,
        )  # fmt: skip
        orphan = enqueue_solves(
            s, mission, mission.windows, mission.path_choices, method="fast",
            max_attempts=3, max_cells=10**6, store=None,
        )  # fmt: skip
        assert orphan[0].id == jobs[0].id  # an active job with the same inputs is reused
        jobs[0].status, jobs[0].attempts = "running", 1
        jobs[0].worker, jobs[0].lease_expires_at = "dead-host:1:0", utcnow()
        ids = [jobs[0].id, levelset[0].id]
    engine.dispose()

    second = service_factory(job_lease_s=1.0)
    done = wait_for_jobs(second.as_("viewer"), ids)
    assert [j["status"] for j in done] == ["successful", "successful"]
    assert done[0]["attempts"] == 2 and "dead-host:1:0 was lost" not in (done[0]["error"] or "")
    with second.client.app.state.runtime.sessions() as s:
        assert s.scalar(select(func.count()).select_from(Policy)) == 2


@pytest.fixture
def dask_scheduler():
    address = os.environ.get(DASK_ENV)
    if not address:
        pytest.fail(
            f"{DASK_ENV} is not set: run `make test` (it starts a Dask scheduler and worker "
            "on 127.0.0.1)"
        )
    return address


@pytest.fixture
def dask_service(dask_scheduler, tmp_path):
    """The service on SQLite with Dask as executor (the database is not what is tested)."""
    service = start_service(
        f"sqlite:///{tmp_path / 'dask.sqlite3'}", tmp_path / "data",
        seed_demo=True, dask_scheduler=dask_scheduler,
    )  # fmt: skip
    yield service
    service.stop()


def test_demo_solves_on_dask(dask_service):
    service = dask_service
    client = service.as_("viewer")
    assert client.get(f"{API}/health").json()["executor"] == "dask"
    jobs = client.get(f"{API}/jobs").json()
    done = wait_for_jobs(client, [j["id"] for j in jobs], timeout=300)
    assert {j["status"] for j in done} == {"successful"}, done
    # They ran in the Dask worker's process, not in this one or an embedded pool.
    assert all(not j["worker"].endswith(f":{os.getpid()}") for j in done)
    assert all(j["progress"] == 100 for j in done)
    policy = client.get(f"{API}/policies/{done[0]['policy_id']}").json()
    meta = decode(client.get(policy["url"]).content).meta
    assert (meta.window, meta.path_choice) == (policy["window"], policy["path_choice"])
