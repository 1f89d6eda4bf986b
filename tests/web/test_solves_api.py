"""Solves and jobs through the API: one job per (window × path choice), reuse of unchanged
inputs, filters, cancel and retry, and a core failure that is not retried."""

import copy
import time
from datetime import datetime

from sqlalchemy import func, select

from app.core.reach import DEFAULT_METHOD
from app.db.models import Job, Policy, utcnow
from tests.support.webtools import (
    TERMINAL,
    channel_spec,
    create_channel_mission,
    wait_for_jobs,
    window_body,
)

API = "/api/v1"


def add_window_and_choice(client, mission_id: int) -> None:
    """A second tidal window ('ebb', a weaker current for half the day) and a second path
    choice ('alt'), so solves fan out to 2 × 2 jobs."""
    base = f"{API}/missions/{mission_id}"
    window = window_body(copy.deepcopy(channel_spec()["windows"][0]))
    window["name"] = "ebb"
    window["validity"] = {"kind": "time_of_day", "start": 21600.0, "end": 64800.0}
    window["flow"]["discharge"] = 192.0
    r = client.post(f"{base}/windows", json=window)
    assert r.status_code == 201, r.text
    r = client.post(f"{base}/path-choices", json={"name": "alt", "shore": ["R1"], "center": ["C"]})
    assert r.status_code == 201, r.text


def solve(client, mission_id: int, **body) -> list[dict]:
    r = client.post(f"{API}/missions/{mission_id}/solves", json=body)
    assert r.status_code == 202, r.text
    return r.json()["jobs"]


def policy_count(service) -> int:
    with service.client.app.state.runtime.sessions() as s:
        return s.scalar(select(func.count()).select_from(Policy))


def test_solves_fan_out_reuse_and_invalidate(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    mid = mission["id"]
    add_window_and_choice(client, mid)

    first = solve(client, mid)
    pairs = [(j["window"], j["path_choice"]) for j in first]
    assert sorted(pairs) == [("all-day", "alt"), ("all-day", "only"), ("ebb", "alt"),
                             ("ebb", "only")]  # fmt: skip
    assert len({j["id"] for j in first}) == 4
    assert len({j["inputs_hash"] for j in first}) == 4
    assert all(j["status"] in ("accepted", "running") and not j["reused"] for j in first)
    assert all(j["method"] == DEFAULT_METHOD and j["mission_id"] == mid for j in first)

    # Posting again at once returns the same active jobs, or (for jobs that finished in the
    # meantime) reused ones; never a second job solving the same inputs.
    again = {(j["window"], j["path_choice"]): j for j in solve(client, mid)}
    done = {
        (j["window"], j["path_choice"]): j for j in wait_for_jobs(client, [j["id"] for j in first])
    }
    for pair, job in again.items():
        if job["reused"]:
            assert job["status"] == "successful"
            assert job["policy_id"] == done[pair]["policy_id"]
        else:
            assert job["id"] == done[pair]["id"]
    assert policy_count(service) == 4

    for job in done.values():
        assert job["status"] == "successful", job
        assert job["progress"] == 100 and job["attempts"] == 1 and job["error"] is None
        assert job["policy_id"] is not None
        assert job["timings"] and all(v >= 0 for v in job["timings"].values()), job["timings"]
        assert datetime.fromisoformat(job["started_at"]) <= datetime.fromisoformat(
            job["finished_at"]
        )
    assert len({j["policy_id"] for j in done.values()}) == 4

    # Once done, unchanged inputs give new jobs that reuse the stored policies, no new rows.
    reused = solve(client, mid)
    assert len(reused) == 4 and not {j["id"] for j in reused} & {j["id"] for j in first}
    for job in reused:
        pair = (job["window"], job["path_choice"])
        assert job["reused"] and job["status"] == "successful" and job["progress"] == 100
        assert job["policy_id"] == done[pair]["policy_id"]
        assert job["inputs_hash"] == done[pair]["inputs_hash"]
        assert job["timings"] == done[pair]["timings"]
    assert policy_count(service) == 4

    # Filtering by names, repeated names counted once.
    picked = solve(client, mid, windows=["ebb", "ebb"], path_choices=["alt"])
    assert [(j["window"], j["path_choice"], j["reused"]) for j in picked] == [("ebb", "alt", True)]

    # Changing a mission parameter changes every input hash: new solves, new policies.
    r = client.patch(f"{API}/missions/{mid}", json={"a_max": 0.5})
    assert r.status_code == 200, r.text
    changed = solve(client, mid, windows=["all-day"], path_choices=["only"])
    (job,) = changed
    assert not job["reused"] and job["inputs_hash"] != done[("all-day", "only")]["inputs_hash"]
    (job,) = wait_for_jobs(client, [job["id"]])
    assert job["status"] == "successful", job
    assert job["policy_id"] not in {j["policy_id"] for j in done.values()}
    assert policy_count(service) == 5
    policy = client.get(f"{API}/policies/{job['policy_id']}").json()
    assert policy["inputs_hash"] == job["inputs_hash"]

    # The fast method (previews) solves the same inputs under its own hash.
    (ls,) = solve(client, mid, windows=["all-day"], path_choices=["only"], method="fast")
    assert ls["method"] == "fast" and ls["inputs_hash"] != job["inputs_hash"]
    (ls,) = wait_for_jobs(client, [ls["id"]])
    assert ls["status"] == "successful", ls
    assert client.get(f"{API}/policies/{ls['policy_id']}").json()["method"] == "fast"

    # Viewers read jobs but cannot enqueue.
    viewer = service.as_("viewer")
    assert viewer.post(f"{API}/missions/{mid}/solves", json={}).status_code == 403
    # Rows: the first 4, the reused ones of the second post, 4 reused, 1 picked, 1 changed,
    # 1 fast.
    rows = 4 + sum(j["reused"] for j in again.values()) + 4 + 1 + 1 + 1
    assert len(viewer.get(f"{API}/jobs", params={"mission_id": mid}).json()) == rows


def test_bad_solve_requests_enqueue_nothing(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    mid = mission["id"]
    base = f"{API}/missions/{mid}/solves"

    r = client.post(base, json={"windows": ["all-day", "spring-tide"]})
    assert r.status_code == 404
    assert "spring-tide" in r.json()["detail"] and "all-day" in r.json()["detail"]
    r = client.post(base, json={"path_choices": ["west"]})
    assert r.status_code == 404 and "west" in r.json()["detail"] and "only" in r.json()["detail"]
    for body in ({"method": "magic"}, {"windows": "all-day"}, {"surprise": True},
                 {"windows": [""]}):  # fmt: skip
        assert client.post(base, json=body).status_code == 422, body
    assert client.post(f"{API}/missions/999/solves", json={}).status_code == 404

    # A mission without tidal windows cannot be solved, and the refusal says why.
    spec = channel_spec()
    body = {k: v for k, v in spec["mission"].items() if k != "regions"}
    empty = client.post(f"{API}/missions", json={**body, "name": "no-windows"}).json()
    ebase = f"{API}/missions/{empty['id']}"
    assert client.put(f"{ebase}/regions", json=spec["mission"]["regions"]).status_code == 200
    assert client.post(f"{ebase}/path-choices", json=spec["choices"][0]).status_code == 201
    r = client.post(f"{ebase}/solves", json={})
    assert r.status_code == 409 and "tidal window" in r.json()["detail"]
    for field in ("windows", "path_choices"):
        r = client.post(base, json={field: []})
        assert r.status_code == 422 and f"{field} is empty" in r.json()["detail"]

    assert client.get(f"{API}/jobs").json() == []


def _settle(service, ids, until=TERMINAL, timeout=120.0) -> list[dict]:
    """Like wait_for_jobs, for a service whose dispatcher only steps when woken."""
    deadline = time.monotonic() + timeout
    while True:
        service.client.app.state.runtime.dispatcher.wake()
        jobs = [service.client.get(f"{API}/jobs/{i}").json() for i in ids]
        if all(j["status"] in until for j in jobs):
            return jobs
        assert time.monotonic() < deadline, [(j["id"], j["status"]) for j in jobs]
        time.sleep(0.05)


def test_job_filters_cancel_and_retry(service_factory):
    # The dispatcher claims one job per step (one worker) and steps only when woken (a
    # request that enqueues, cancels or retries; or _settle): the last job stays accepted.
    service = service_factory(job_poll_s=3600.0)
    client = service.as_("planner")
    mid = create_channel_mission(client)["id"]
    add_window_and_choice(client, mid)
    ids = [j["id"] for j in solve(client, mid)]
    last = ids[-1]

    assert client.get(f"{API}/jobs/{last}").json()["status"] == "accepted"
    assert service.as_("viewer").post(f"{API}/jobs/{last}/cancel").status_code == 403
    r = service.as_("planner").post(f"{API}/jobs/{last}/cancel")
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "dismissed" and r.json()["finished_at"] is not None
    r = client.post(f"{API}/jobs/{last}/cancel")
    assert r.status_code == 409 and "dismissed" in r.json()["detail"]

    jobs = {j["id"]: j for j in _settle(service, ids)}
    assert [jobs[i]["status"] for i in ids] == ["successful"] * 3 + ["dismissed"]
    assert jobs[last]["policy_id"] is None and jobs[last]["attempts"] == 0
    assert policy_count(service) == 3

    viewer = service.as_("viewer")
    listed = viewer.get(f"{API}/jobs", params={"mission_id": mid}).json()
    assert [j["id"] for j in listed] == sorted(ids, reverse=True)
    dismissed = viewer.get(f"{API}/jobs", params={"status": "dismissed"}).json()
    assert [j["id"] for j in dismissed] == [last]
    ok = viewer.get(f"{API}/jobs", params={"mission_id": mid, "status": "successful"}).json()
    assert sorted(j["id"] for j in ok) == ids[:3]
    assert viewer.get(f"{API}/jobs", params={"mission_id": mid + 1}).json() == []
    assert viewer.get(f"{API}/jobs", params={"limit": 2}).json()[-1]["id"] == ids[-2]
    assert viewer.get(f"{API}/jobs", params={"status": "lost"}).status_code == 422
    assert viewer.get(f"{API}/jobs", params={"limit": 0}).status_code == 422
    assert viewer.get(f"{API}/jobs/{ids[0]}").json() == jobs[ids[0]]
    r = viewer.get(f"{API}/jobs/{last + 100}")
    assert r.status_code == 404 and str(last + 100) in r.json()["detail"]

    client = service.as_("planner")
    r = client.post(f"{API}/jobs/{ids[0]}/cancel")
    assert r.status_code == 409 and "successful" in r.json()["detail"]
    r = client.post(f"{API}/jobs/{ids[0]}/retry")
    assert r.status_code == 409 and "successful" in r.json()["detail"]
    assert client.post(f"{API}/jobs/{last + 100}/retry").status_code == 404
    assert service.as_("viewer").post(f"{API}/jobs/{last}/retry").status_code == 403

    # A retry after the mission changed would make a policy of the old inputs the newest of
    # its window: refused. Changing the value back makes the inputs current again.
    client = service.as_("planner")
    a_max = client.get(f"{API}/missions/{mid}").json()["a_max"]
    assert client.patch(f"{API}/missions/{mid}", json={"a_max": a_max + 0.05}).status_code == 200
    r = client.post(f"{API}/jobs/{last}/retry")
    assert r.status_code == 409 and "changed" in r.json()["detail"], r.text
    assert client.patch(f"{API}/missions/{mid}", json={"a_max": a_max}).status_code == 200

    # Nor is a retry while another job solves the same inputs.
    (dup,) = solve(client, mid, windows=["ebb"], path_choices=["alt"])
    assert dup["id"] != last and dup["inputs_hash"] == jobs[last]["inputs_hash"]
    assert dup["status"] in ("accepted", "running") and not dup["reused"]
    r = client.post(f"{API}/jobs/{last}/retry")
    assert r.status_code == 409 and f"job {dup['id']}" in r.json()["detail"], r.text
    assert client.post(f"{API}/jobs/{dup['id']}/cancel").json()["status"] == "dismissed"

    r = client.post(f"{API}/jobs/{last}/retry")
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "accepted" and r.json()["finished_at"] is None
    (job, dup) = _settle(service, [last, dup["id"]])
    assert job["status"] == "successful" and job["attempts"] == 1 and job["policy_id"]
    assert dup["status"] == "dismissed" and dup["policy_id"] is None
    assert policy_count(service) == 4


def test_bad_input_fails_once_with_the_core_error(service):
    client = service.as_("planner")
    mid = create_channel_mission(client)["id"]
    (good,) = wait_for_jobs(client, [j["id"] for j in solve(client, mid)])
    assert good["status"] == "successful", good

    sessions = service.client.app.state.runtime.sessions
    with sessions.begin() as s:
        template = s.get(Job, good["id"])
        # A cell limit the channel's grid exceeds: the core refuses it (GridTooLarge), and
        # the same inputs would fail the same way on every attempt.
        too_big = Job(
            mission_id=mid, window_id=template.window_id, path_choice_id=template.path_choice_id,
            method=template.method, inputs_hash=template.inputs_hash,
            spec={**template.spec, "max_cells": 100},
            max_attempts=3, created_at=utcnow(),
        )  # fmt: skip
        s.add(too_big)
        s.flush()
        job_id = too_big.id
    service.client.app.state.runtime.dispatcher.wake()

    (job,) = wait_for_jobs(client, [job_id])
    assert job["status"] == "failed" and job["attempts"] == 1, job
    assert "cells" in job["error"] and "100" in job["error"], job["error"]
    assert not job["error"].startswith("gave up")
    assert job["policy_id"] is None and job["finished_at"] is not None
    assert policy_count(service) == 1

    # Retrying a failed job is allowed (the operator may have fixed something); it fails again.
    r = client.post(f"{API}/jobs/{job_id}/retry")
    assert r.status_code == 200 and r.json()["status"] == "accepted"
    (job,) = wait_for_jobs(client, [job_id])
    assert job["status"] == "failed" and job["attempts"] == 1
