"""The drifter registry and each drifter's manifest through the API."""

import copy
import hashlib

from app.core.policyfile import decode
from app.db.models import Policy
from tests.support.webtools import (
    channel_spec,
    create_channel_mission,
    mission_body,
    wait_for_jobs,
    window_body,
)

API = "/api/v1"


def channel_with_two_windows(client, name: str = "channel") -> dict:
    """The channel mission with a second window ('ebb') and a second path choice ('alt')."""
    mission = create_channel_mission(client, name=name)
    base = f"{API}/missions/{mission['id']}"
    window = window_body(copy.deepcopy(channel_spec()["windows"][0]))
    window["name"] = "ebb"
    window["validity"] = {"kind": "time_of_day", "start": 21600.0, "end": 64800.0}
    window["flow"]["discharge"] = 192.0
    assert client.post(f"{base}/windows", json=window).status_code == 201
    choice = {"name": "alt", "shore": ["R1"], "center": ["C"]}
    assert client.post(f"{base}/path-choices", json=choice).status_code == 201
    return mission


def test_drifter_registry(service):
    client = service.as_("planner")
    mission = channel_with_two_windows(client)
    mid = mission["id"]
    body = {"name": "d-01", "mission_id": mid, "path_choice": "only"}

    assert service.as_("viewer").post(f"{API}/drifters", json=body).status_code == 403
    client = service.as_("planner")
    r = client.post(f"{API}/drifters", json=body)
    assert r.status_code == 201, r.text
    drifter = r.json()
    assert drifter.pop("token").startswith("dd_")  # the device secret, shown this once
    assert {k: drifter[k] for k in body} == body and drifter["created_at"]
    did = drifter["id"]

    r = client.post(f"{API}/drifters", json={**body, "path_choice": "alt"})
    assert r.status_code == 409 and "d-01" in r.json()["detail"]
    r = client.post(f"{API}/drifters", json={**body, "name": "d-02", "path_choice": "west"})
    assert r.status_code == 404
    assert "west" in r.json()["detail"] and "'only'" in r.json()["detail"]
    assert "'alt'" in r.json()["detail"]
    r = client.post(f"{API}/drifters", json={**body, "name": "d-02", "mission_id": mid + 1})
    assert r.status_code == 404 and str(mid + 1) in r.json()["detail"]
    for bad in ({**body, "name": ""}, {**body, "extra": 1}, {"name": "d-03", "mission_id": mid},
                {**body, "name": "a\nb"}, {**body, "mission_id": "one"}):  # fmt: skip
        assert client.post(f"{API}/drifters", json=bad).status_code == 422, bad

    viewer = service.as_("viewer")
    assert viewer.get(f"{API}/drifters").json() == [drifter]
    assert viewer.get(f"{API}/drifters/{did}").json() == drifter
    assert viewer.get(f"{API}/drifters/{did + 1}").status_code == 404
    assert viewer.patch(f"{API}/drifters/{did}", json={"path_choice": "alt"}).status_code == 403
    assert viewer.delete(f"{API}/drifters/{did}").status_code == 403

    client = service.as_("planner")
    r = client.patch(f"{API}/drifters/{did}", json={"path_choice": "alt"})
    assert r.status_code == 200 and r.json()["path_choice"] == "alt"
    r = client.patch(f"{API}/drifters/{did}", json={"path_choice": "east"})
    assert r.status_code == 404 and "east" in r.json()["detail"] and "'alt'" in r.json()["detail"]
    for missing in (mid + 1, 0, -1):
        r = client.patch(f"{API}/drifters/{did}", json={"mission_id": missing})
        assert r.status_code == 404, (missing, r.text)
    assert client.patch(f"{API}/drifters/{did}", json={"extra": 1}).status_code == 422

    # Moving to another mission needs a path choice of that mission.
    other = client.post(f"{API}/missions", json=mission_body(channel_spec(), name="other")).json()
    obase = f"{API}/missions/{other['id']}"
    assert (
        client.put(f"{obase}/regions", json=channel_spec()["mission"]["regions"]).status_code == 200
    )
    choice = {"name": "north", "shore": ["R1"], "center": ["C"]}
    assert client.post(f"{obase}/path-choices", json=choice).status_code == 201
    r = client.patch(f"{API}/drifters/{did}", json={"mission_id": other["id"]})
    assert r.status_code == 409 and "path choice" in r.json()["detail"]
    r = client.patch(
        f"{API}/drifters/{did}", json={"mission_id": other["id"], "path_choice": "alt"}
    )
    assert r.status_code == 404 and "'north'" in r.json()["detail"]
    assert client.get(f"{API}/drifters/{did}").json()["mission_id"] == mid
    r = client.patch(
        f"{API}/drifters/{did}", json={"mission_id": other["id"], "path_choice": "north"}
    )
    assert r.status_code == 200
    assert (r.json()["mission_id"], r.json()["path_choice"]) == (other["id"], "north")

    assert client.delete(f"{API}/drifters/{did}").status_code == 204
    assert client.get(f"{API}/drifters/{did}").status_code == 404
    assert client.get(f"{API}/drifters/{did}/manifest").status_code == 404
    assert client.delete(f"{API}/drifters/{did}").status_code == 404
    assert client.get(f"{API}/drifters").json() == []
    # The name is free again.
    assert client.post(f"{API}/drifters", json=body).status_code == 201
    # A path choice with drifters on it is not deleted from under them.
    r = client.delete(f"{API}/missions/{mid}/path-choices/only")
    assert r.status_code == 409 and "d-01" in r.json()["detail"]
    assert [d["name"] for d in client.get(f"{API}/drifters").json()] == ["d-01"]
    assert client.delete(f"{API}/missions/{mid}/path-choices/alt").status_code == 204


def test_manifest_follows_the_solves(service):
    client = service.as_("planner")
    mission = channel_with_two_windows(client)
    mid = mission["id"]
    ids = {}
    for name, choice in (("d-only", "only"), ("d-alt", "alt")):
        r = client.post(
            f"{API}/drifters", json={"name": name, "mission_id": mid, "path_choice": choice}
        )
        assert r.status_code == 201, r.text
        ids[name] = r.json()["id"]

    viewer = service.as_("viewer")
    manifest = viewer.get(f"{API}/drifters/{ids['d-only']}/manifest").json()
    reference = {
        "epoch": "2026-12-01T00:00:00Z",
        "epoch_unix_s": 1796083200.0,
        "period_s": 44712.0,
        "constituent": "M2",
    }
    assert manifest == {"drifter": "d-only", "mission": "channel", "path_choice": "only",
                        "tidal_reference": reference, "policies": [],
                        "missing": ["all-day", "ebb"], "publication_id": None}  # fmt: skip

    # Solve one window only: the other stays missing.
    client = service.as_("planner")
    r = client.post(f"{API}/missions/{mid}/solves", json={"windows": ["all-day"]})
    assert r.status_code == 202, r.text
    jobs = wait_for_jobs(client, [j["id"] for j in r.json()["jobs"]])
    assert all(j["status"] == "successful" for j in jobs), jobs
    policy_of = {j["path_choice"]: j["policy_id"] for j in jobs}

    viewer = service.as_("viewer")
    for name, choice in (("d-only", "only"), ("d-alt", "alt")):
        manifest = viewer.get(f"{API}/drifters/{ids[name]}/manifest").json()
        assert manifest["path_choice"] == choice and manifest["missing"] == ["ebb"]
        (entry,) = manifest["policies"]
        assert entry["window"] == "all-day" and entry["policy_id"] == policy_of[choice]
        assert entry["validity"] == {"kind": "time_of_day", "start": 0.0, "end": 0.0}
        policy = viewer.get(f"{API}/policies/{entry['policy_id']}").json()
        assert (entry["sha256"], entry["size"], entry["url"]) == (
            policy["sha256"], policy["size"], policy["url"],
        )  # fmt: skip
        r = viewer.get(entry["url"])
        assert r.status_code == 200 and len(r.content) == entry["size"]
        assert hashlib.sha256(r.content).hexdigest() == entry["sha256"]
        assert r.headers["etag"] == f'"{entry["sha256"]}"'
        meta = decode(r.content).meta
        assert (meta.window, meta.path_choice) == ("all-day", choice)

    # After every window is solved, nothing is missing; the windows come in mission order.
    client = service.as_("planner")
    r = client.post(f"{API}/missions/{mid}/solves", json={"path_choices": ["only"]})
    jobs = wait_for_jobs(client, [j["id"] for j in r.json()["jobs"]])
    assert [j["reused"] for j in jobs] == [True, False]
    manifest = viewer.get(f"{API}/drifters/{ids['d-only']}/manifest").json()
    assert manifest["missing"] == [] and [e["window"] for e in manifest["policies"]] == [
        "all-day", "ebb",
    ]  # fmt: skip
    first = manifest["policies"][0]

    # After a change, the window's older policy is listed, marked not current, until it is
    # re-solved; the re-solve moves the drifter to the new policy.
    client.patch(f"{API}/missions/{mid}", json={"a_max": 0.5})
    manifest = viewer.get(f"{API}/drifters/{ids['d-only']}/manifest").json()
    assert first["current"] is True and manifest["policies"][0] == {**first, "current": False}
    r = client.post(
        f"{API}/missions/{mid}/solves", json={"windows": ["all-day"], "path_choices": ["only"]}
    )
    (job,) = wait_for_jobs(client, [r.json()["jobs"][0]["id"]])
    manifest = viewer.get(f"{API}/drifters/{ids['d-only']}/manifest").json()
    newest = manifest["policies"][0]
    assert newest["policy_id"] == job["policy_id"] != first["policy_id"]
    assert newest["sha256"] != first["sha256"]
    assert decode(viewer.get(newest["url"]).content).meta.a_max == 0.5

    # A solve of the old inputs that finishes later (a slower worker) does not displace it.
    with service.client.app.state.runtime.sessions.begin() as s:
        old = s.get(Policy, first["policy_id"])
        late = Policy(**{c.key: getattr(old, c.key) for c in Policy.__table__.columns
                         if c.key != "id"})  # fmt: skip
        s.add(late)
        s.flush()
        assert late.id > newest["policy_id"]
    manifest = viewer.get(f"{API}/drifters/{ids['d-only']}/manifest").json()
    assert manifest["policies"][0] == newest
