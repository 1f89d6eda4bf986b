"""Publishing a policy set (POST …/publish, GET …/publications): once a mission is
published, drifter manifests serve the latest publication's policies, whatever is solved
after it, until the next publication. On both databases."""

from __future__ import annotations

import copy

from sqlalchemy import func, select
from test_telemetry_api import as_json, derive, events, post_json, register, seconds_ago, track
from webtools import channel_spec, create_channel_mission, wait_for_jobs, window_body

from app.db.models import Publication, PublicationEntry

API = "/api/v1"


def solve(service, mission_id, **body) -> list[dict]:
    r = service.as_("planner").post(f"{API}/missions/{mission_id}/solves", json=body)
    assert r.status_code == 202, r.text
    jobs = wait_for_jobs(service.as_("viewer"), [j["id"] for j in r.json()["jobs"]])
    assert {j["status"] for j in jobs} == {"successful"}, jobs
    return jobs


def manifest(service, drifter_id) -> dict:
    r = service.as_("viewer").get(f"{API}/drifters/{drifter_id}/manifest")
    assert r.status_code == 200, r.text
    return r.json()


def served(service, drifter_id) -> dict[str, str]:
    return {e["window"]: e["sha256"] for e in manifest(service, drifter_id)["policies"]}


def publish(service, mission_id, role="planner"):
    return service.as_(role).post(f"{API}/missions/{mission_id}/publish")


def test_a_publication_freezes_what_drifters_download(service):
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    r = service.as_("planner").post(
        f"{API}/drifters", json={"name": "d-1", "mission_id": mid, "path_choice": "only"}
    )
    assert r.status_code == 201, r.text
    drifter = r.json()["id"]

    # Nothing solved yet: nothing to publish, and the refusal names what is missing.
    r = publish(service, mid)
    assert r.status_code == 409, r.text
    assert "(all-day, only)" in r.json()["detail"] and "solve" in r.json()["detail"]
    assert service.as_("viewer").get(f"{API}/missions/{mid}/publications").json() == []

    # Before any publication the manifest follows the solves.
    solve(service, mid)
    first = served(service, drifter)
    assert list(first) == ["all-day"] and manifest(service, drifter)["publication_id"] is None
    r = publish(service, mid)
    assert r.status_code == 201, r.text
    pub1 = r.json()
    assert pub1["mission_id"] == mid and pub1["created_by"] == "planner"
    (entry,) = pub1["entries"]
    assert entry == {
        "window": "all-day",
        "path_choice": "only",
        "policy_id": manifest(service, drifter)["policies"][0]["policy_id"],
        "sha256": first["all-day"],
        "current": True,
    }
    assert manifest(service, drifter)["publication_id"] == pub1["id"]

    # Re-solve with changed inputs: a new policy, but drifters keep the published one.
    r = service.as_("planner").patch(f"{API}/missions/{mid}", json={"a_max": 0.5})
    assert r.status_code == 200, r.text
    (job,) = solve(service, mid)
    new_sha = service.as_("viewer").get(f"{API}/policies/{job['policy_id']}").json()["sha256"]
    assert new_sha != first["all-day"]
    assert served(service, drifter) == first
    assert manifest(service, drifter)["publication_id"] == pub1["id"]
    # The policy file the drifter downloads is still the published one, by its own secret.
    device = service.as_("planner").post(f"{API}/drifters/{drifter}/token").json()["token"]
    service.client.headers["Authorization"] = f"Bearer {device}"
    r = service.client.get(f"{API}/drifters/{drifter}/manifest")
    assert [e["sha256"] for e in r.json()["policies"]] == [first["all-day"]]

    # Publishing again freezes the new policy.
    r = publish(service, mid)
    assert r.status_code == 201, r.text
    pub2 = r.json()
    assert [e["sha256"] for e in pub2["entries"]] == [new_sha]
    assert pub2["entries"][0]["current"] is True
    assert served(service, drifter) == {"all-day": new_sha}
    listed = service.as_("viewer").get(f"{API}/missions/{mid}/publications").json()
    assert [p["id"] for p in listed] == [pub2["id"], pub1["id"]]
    assert listed[1] == pub1

    # An edit not yet solved: publishing now freezes the stand-in, marked not current.
    r = service.as_("planner").patch(f"{API}/missions/{mid}", json={"a_max": 0.55})
    assert r.status_code == 200
    r = publish(service, mid)
    assert r.status_code == 201, r.text
    assert r.json()["entries"][0]["sha256"] == new_sha
    assert r.json()["entries"][0]["current"] is False


def test_windows_and_choices_added_after_a_publication_wait_for_the_next(service):
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    base = f"{API}/missions/{mid}"
    planner = service.as_("planner")
    r = planner.post(
        f"{API}/drifters", json={"name": "d-1", "mission_id": mid, "path_choice": "only"}
    )
    drifter = r.json()["id"]
    solve(service, mid)
    assert publish(service, mid).status_code == 201
    window = window_body(copy.deepcopy(channel_spec()["windows"][0]))
    window["name"] = "ebb"
    window["validity"] = {"kind": "time_of_day", "start": 21600.0, "end": 64800.0}
    window["flow"]["discharge"] = 192.0
    assert service.as_("planner").post(f"{base}/windows", json=window).status_code == 201
    solve(service, mid, windows=["ebb"])
    # Solved, but not published: the drifter does not get it yet.
    m = manifest(service, drifter)
    assert list(served(service, drifter)) == ["all-day"] and m["missing"] == ["ebb"]
    # A new path choice without a policy blocks the next publication, named.
    choice = {"name": "alt", "shore": ["R1"], "center": ["C"]}
    assert service.as_("planner").post(f"{base}/path-choices", json=choice).status_code == 201
    r = publish(service, mid)
    assert r.status_code == 409
    detail = r.json()["detail"]
    assert "(all-day, alt)" in detail and "(ebb, alt)" in detail and "only" not in detail
    with service.client.app.state.sessions() as session:  # nothing half-written
        assert session.scalar(select(func.count()).select_from(Publication)) == 1
        assert session.scalar(select(func.count()).select_from(PublicationEntry)) == 1
    solve(service, mid)
    r = publish(service, mid)
    assert r.status_code == 201, r.text
    assert {(e["window"], e["path_choice"]) for e in r.json()["entries"]} == {
        ("all-day", "only"), ("ebb", "only"), ("all-day", "alt"), ("ebb", "alt"),
    }  # fmt: skip
    assert list(served(service, drifter)) == ["all-day", "ebb"]
    # Deleting a published window takes its entries with it; the rest is still served.
    assert service.as_("planner").delete(f"{base}/windows/ebb").status_code == 204
    assert list(served(service, drifter)) == ["all-day"]
    listed = service.as_("viewer").get(f"{base}/publications").json()
    assert {e["window"] for e in listed[0]["entries"]} == {"all-day"}


def test_publication_roles_and_unknown_missions(service):
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    r = publish(service, mid, role="viewer")
    assert r.status_code == 403 and "needs the planner role" in r.json()["detail"]
    assert service.as_("viewer").get(f"{API}/missions/{mid}/publications").status_code == 200
    for url in (f"{API}/missions/424242/publish", f"{API}/missions/424242/publications"):
        method = "POST" if url.endswith("publish") else "GET"
        r = service.as_("planner").request(method, url)
        assert r.status_code == 404 and "424242" in r.json()["detail"], url
    # The endpoint takes no body: whatever is sent is not read, and nothing is published.
    r = service.as_("planner").post(
        f"{API}/missions/{mid}/publish", content=b'{"entries": [{"policy_id": 1}]}',
        headers={"content-type": "application/json"},
    )  # fmt: skip
    assert r.status_code == 409
    r = service.as_("planner").post(
        f"{API}/missions/{mid}/publish", content=b"x" * (5 * 2**20),
        headers={"content-type": "application/json"},
    )  # fmt: skip
    assert r.status_code == 413
    r = service.as_("planner").post(f"{API}/missions/abc/publish")
    assert r.status_code == 422


def test_the_event_deriver_checks_fixes_against_the_publication(service):
    """A drifter reporting the published policy after a re-solve is not a mismatch; one
    reporting the newer, unpublished policy is (the deriver asks the same rule)."""
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    solve(service, mid)
    assert publish(service, mid).status_code == 201
    honest, ahead = (register(service, mid, name) for name in ("honest", "ahead"))
    published = served(service, honest["id"])["all-day"]
    assert (
        service.as_("planner").patch(f"{API}/missions/{mid}", json={"a_max": 0.5}).status_code
        == 200
    )
    (job,) = solve(service, mid)
    newer = service.as_("viewer").get(f"{API}/policies/{job['policy_id']}").json()["sha256"]
    assert newer != published and served(service, ahead["id"])["all-day"] == published
    start = seconds_ago(60)
    for drifter, sha in ((honest, published), (ahead, newer)):
        fixes = track([0] * 5, "ddddd", start, y0=800, policy_sha=sha[:12])
        reply = post_json(service, drifter["token"], [as_json(f) for f in fixes]).json()
        assert reply["accepted"] == 5, reply
    derive(service)
    assert [e["kind"] for e in events(service, drifter_id=honest["id"])] == []
    (mismatch,) = events(service, drifter_id=ahead["id"], kind="policy_mismatch")
    assert mismatch["detail"]["served"] == published
