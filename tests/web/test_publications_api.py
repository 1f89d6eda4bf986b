"""Publishing a policy set (POST …/publish, GET …/publications, GET …/publication-check):
once a mission is published, drifter manifests serve the latest publication's policies,
whatever is solved after it, until the next publication. A set with an outdated, uncertified
or failing policy, or a cycle its windows do not cover, is refused unless a planner overrides
with a reason, which the publication records. On both databases."""

from __future__ import annotations

import copy
import hashlib

import pytest
from hypothesis import given
from hypothesis import strategies as st
from sqlalchemy import func, select

from app.core.onboard.format import Validity
from app.db.models import Mission, PathChoice, Policy, Publication, PublicationEntry, TidalWindow
from app.services.manifest import uncovered
from app.services.solves import current_inputs_hash
from tests.support.telemetry import as_json, derive, events, post_json, register, seconds_ago, track
from tests.support.webtools import (
    channel_spec,
    create_channel_mission,
    mission_body,
    wait_for_jobs,
    window_body,
)

API = "/api/v1"
PASSED = {
    "ok": True, "cells_checked": 1200, "violations_before_repair": 0, "worst_excess_s": 0.0,
    "beachable_outside_danger": 0,
}  # fmt: skip
"""A certificate that passed, in the shape the solver stores in ``feasibility``."""
FEASIBLE = {"ok": True, "danger_cells": 40, "entry_cells": 120, "failing_cells": 0,
            "failing_fraction": 0.0, "worst_deficit_s": None}  # fmt: skip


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


def publish(service, mission_id, role="planner", **body):
    url = f"{API}/missions/{mission_id}/publish"
    return service.as_(role).post(url, json=body) if body else service.as_(role).post(url)


def check(service, mission_id) -> dict:
    r = service.as_("viewer").get(f"{API}/missions/{mission_id}/publication-check")
    assert r.status_code == 200, r.text
    return r.json()


def publications(service, mission_id) -> list[dict]:
    r = service.as_("viewer").get(f"{API}/missions/{mission_id}/publications")
    assert r.status_code == 200, r.text
    return r.json()


def counts(service) -> tuple[int, int]:
    with service.client.app.state.runtime.sessions() as session:
        return (
            session.scalar(select(func.count()).select_from(Publication)),
            session.scalar(select(func.count()).select_from(PublicationEntry)),
        )


def freeze(service, mission_id) -> dict:
    """Publish whatever the solver made: the tests calling this are about what a publication
    freezes, not about what refuses one, so they give an override (not recorded when nothing
    is refused) and hold whether or not the solver certifies the channel."""
    r = publish(service, mission_id, override={"reason": "freezing under test"})
    assert r.status_code == 201, r.text
    return r.json()


def add_policy(service, mission_id, window, choice, feasibility=None) -> int:
    """A policy row for (window, choice) built from the mission's current inputs, without a
    solve (no file: publishing and manifests read only the row); its feasibility report is
    ``feasibility``, by default a feasible one with a certificate that passed."""
    report = {**FEASIBLE, "certificate": PASSED} if feasibility is None else feasibility
    with service.client.app.state.runtime.sessions.begin() as session:
        mission = session.get(Mission, mission_id)
        w = session.scalar(
            select(TidalWindow).where(
                TidalWindow.mission_id == mission_id, TidalWindow.name == window
            )
        )
        c = session.scalar(
            select(PathChoice).where(PathChoice.mission_id == mission_id, PathChoice.name == choice)
        )
        digest = current_inputs_hash(session, w, c, "fast")
        policy = Policy(
            mission_id=mission.id, window_id=w.id, path_choice_id=c.id, inputs_hash=digest,
            sha256=hashlib.sha256(f"{digest}{window}{choice}".encode()).hexdigest(), size=1000,
            method="fast", feasibility=report, timings={}, preview={},
        )  # fmt: skip
        session.add(policy)
        session.flush()
        return policy.id


def drifter_on(service, mission_id, name="d-1", choice="only") -> int:
    r = service.as_("planner").post(
        f"{API}/drifters", json={"name": name, "mission_id": mission_id, "path_choice": choice}
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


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
    pub1 = freeze(service, mid)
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
    pub2 = freeze(service, mid)
    assert [e["sha256"] for e in pub2["entries"]] == [new_sha]
    assert pub2["entries"][0]["current"] is True
    assert served(service, drifter) == {"all-day": new_sha}
    listed = service.as_("viewer").get(f"{API}/missions/{mid}/publications").json()
    assert [p["id"] for p in listed] == [pub2["id"], pub1["id"]]
    assert listed[1] == pub1

    # An edit not yet solved: the stand-in is refused, and with an override it is frozen,
    # marked not current.
    r = service.as_("planner").patch(f"{API}/missions/{mid}", json={"a_max": 0.55})
    assert r.status_code == 200
    r = publish(service, mid)
    assert r.status_code == 409 and "(all-day, only) is outdated" in r.json()["detail"]
    r = publish(service, mid, override={"reason": "a_max trial, drifters stay on the old set"})
    assert r.status_code == 201, r.text
    assert r.json()["entries"][0]["sha256"] == new_sha
    assert r.json()["entries"][0]["current"] is False
    assert "outdated" in {p["kind"] for p in r.json()["override"]["problems"]}
    assert manifest(service, drifter)["policies"][0]["current"] is False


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
    freeze(service, mid)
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
    for body in ({}, {"override": {"reason": "go anyway"}}):  # no override publishes nothing
        r = publish(service, mid, **body)
        assert r.status_code == 409
        detail = r.json()["detail"]
        assert "(all-day, alt)" in detail and "(ebb, alt)" in detail and "only" not in detail
        assert counts(service) == (1, 1)  # nothing half-written
    solve(service, mid)
    assert {(e["window"], e["path_choice"]) for e in freeze(service, mid)["entries"]} == {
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
    urls = ("publish", "publications", "publication-check")
    for url in (f"{API}/missions/424242/{u}" for u in urls):
        method = "POST" if url.endswith("publish") else "GET"
        r = service.as_("planner").request(method, url)
        assert r.status_code == 404 and "424242" in r.json()["detail"], url
    # The body takes an override only: a client cannot choose the entries.
    r = service.as_("planner").post(
        f"{API}/missions/{mid}/publish", content=b'{"entries": [{"policy_id": 1}]}',
        headers={"content-type": "application/json"},
    )  # fmt: skip
    assert r.status_code == 422 and "entries: Extra inputs are not permitted" in r.text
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
    freeze(service, mid)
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


def test_an_edited_window_outdates_its_policy_and_publishing_it_needs_an_override(service):
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    drifter = drifter_on(service, mid)
    window = window_body(copy.deepcopy(channel_spec()["windows"][0]))

    def tidal_amplitude(value: float) -> None:
        window["flow"]["tidal_amplitude"] = value
        r = service.as_("planner").put(f"{API}/missions/{mid}/windows/all-day", json=window)
        assert r.status_code == 200, r.text

    tidal_amplitude(80.0)
    policy_id = add_policy(service, mid, "all-day", "only")
    solved_from = service.as_("viewer").get(f"{API}/policies/{policy_id}").json()["inputs_hash"]
    ready = check(service, mid)
    assert (ready["ready"], ready["blocked"], ready["refusal"], ready["problems"]) == (
        True, False, None, [],
    )  # fmt: skip
    (entry,) = ready["entries"]
    assert (entry["policy_id"], entry["current"], entry["certified"], entry["feasible"]) == (
        policy_id, True, True, True,
    )  # fmt: skip
    assert len(entry["current_inputs"]) == 2 and solved_from in entry["current_inputs"]
    r = publish(service, mid)
    assert r.status_code == 201 and r.json()["override"] is None, r.text
    first = r.json()
    (served_entry,) = manifest(service, drifter)["policies"]
    assert {k: served_entry[k] for k in ("current", "certified", "feasible", "overridden")} == {
        "current": True, "certified": True, "feasible": True, "overridden": False,
    }  # fmt: skip

    # The tidal amplitude goes from 80 to 90 m³/s: the policy no longer fits the window.
    tidal_amplitude(90.0)
    (served_entry,) = manifest(service, drifter)["policies"]
    assert served_entry["policy_id"] == policy_id and served_entry["current"] is False
    assert served_entry["overridden"] is False
    assert publications(service, mid)[0]["entries"][0]["current"] is True  # when published
    outdated = check(service, mid)
    assert outdated["ready"] is False and outdated["blocked"] is False
    assert outdated["entries"][0]["current"] is False
    assert solved_from not in outdated["entries"][0]["current_inputs"]
    (problem,) = outdated["problems"]
    assert problem == {
        "kind": "outdated", "window": "all-day", "path_choice": "only", "policy_id": policy_id,
        "message": f"(all-day, only): policy #{policy_id} is outdated: the mission's inputs "
        "changed since it was solved",
    }  # fmt: skip

    for body in ({}, {"override": None}):
        r = publish(service, mid, **body)
        assert r.status_code == 409, r.text
        assert r.json()["detail"] == outdated["refusal"]
        assert r.json()["detail"] == (
            "mission 'channel' was not published: the policy of (all-day, only) is outdated "
            "(solved from inputs the mission no longer has); solve the outdated pairs again, or "
            'publish with an override that gives a reason ({"override": {"reason": "..."}})'
        )
    assert counts(service) == (1, 1)

    reason = 'flood tide trial <script>alert("x")</script> — ebb data due at 06:00 ✓'
    r = publish(service, mid, override={"reason": f"  {reason} "})
    assert r.status_code == 201, r.text
    pub = r.json()
    override = pub["override"]
    assert override["reason"] == reason  # verbatim, the padding stripped
    assert override["by"] == "planner" and override["at"] == pub["created_at"]
    assert override["problems"] == outdated["problems"]
    assert pub["entries"][0]["policy_id"] == policy_id and pub["entries"][0]["current"] is False
    listed = publications(service, mid)
    assert [p["id"] for p in listed] == [pub["id"], first["id"]]
    assert listed[0] == pub and listed[1]["override"] is None
    (served_entry,) = manifest(service, drifter)["policies"]
    assert (served_entry["policy_id"], served_entry["current"], served_entry["overridden"]) == (
        policy_id, False, True,
    )  # fmt: skip

    # Solved again from the new inputs: nothing to refuse, and an override is not recorded.
    fresh = add_policy(service, mid, "all-day", "only")
    assert check(service, mid)["ready"] is True
    r = publish(service, mid, override={"reason": "habit"})
    assert r.status_code == 201 and r.json()["override"] is None, r.text
    (served_entry,) = manifest(service, drifter)["policies"]
    assert served_entry["policy_id"] == fresh and served_entry["overridden"] is False


def test_uncertified_and_failing_policies_are_refused(service):
    """A policy without a certificate (as every one solved before certification), one whose
    certificate did not pass and one whose feasibility check failed are each named."""
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    for name in ("alt", "far"):
        choice = {"name": name, "shore": ["R1"], "center": ["C"]}
        r = service.as_("planner").post(f"{API}/missions/{mid}/path-choices", json=choice)
        assert r.status_code == 201, r.text
    legacy = add_policy(service, mid, "all-day", "only", dict(FEASIBLE))
    refuted = add_policy(
        service, mid, "all-day", "alt", {**FEASIBLE, "certificate": {**PASSED, "ok": False}}
    )
    failing = {**FEASIBLE, "ok": False, "failing_cells": 7, "failing_fraction": 7 / 120}
    infeasible = add_policy(service, mid, "all-day", "far", {**failing, "certificate": PASSED})
    drifter = drifter_on(service, mid, choice="far")
    (served_entry,) = manifest(service, drifter)["policies"]  # never published: the newest
    assert (served_entry["certified"], served_entry["feasible"]) == (True, False)

    result = check(service, mid)
    states = {
        e["path_choice"]: (e["current"], e["certified"], e["feasible"]) for e in result["entries"]
    }
    assert states == {
        "only": (True, False, True), "alt": (True, False, True), "far": (True, True, False),
    }  # fmt: skip
    assert [(p["kind"], p["path_choice"], p["policy_id"], p["message"]) for p in result["problems"]] == [
        ("uncertified", "only", legacy,
         f"(all-day, only): policy #{legacy} is uncertified: it has no safety certificate"),
        ("uncertified", "alt", refuted,
         f"(all-day, alt): policy #{refuted} is uncertified: its safety certificate did not pass"),
        ("failing", "far", infeasible,
         f"(all-day, far): policy #{infeasible} is failing: its feasibility check did not pass "
         "(7 of 120 entry cells)"),
    ]  # fmt: skip
    r = publish(service, mid)
    assert r.status_code == 409
    assert (
        r.json()["detail"]
        == result["refusal"]
        == (
            "mission 'channel' was not published: the policies of (all-day, only) and (all-day, alt) "
            "are uncertified (no safety certificate that passed); the policy of (all-day, far) is "
            "failing (entry cells cannot reach the centre in time); re-solve or fix the uncertified "
            "ones, fix what makes the failing ones fail, or publish with an override that gives a "
            'reason ({"override": {"reason": "..."}})'
        )
    )
    assert counts(service) == (0, 0)
    r = publish(service, mid, override={"reason": "bench trial in the test basin"})
    assert r.status_code == 201, r.text
    assert r.json()["override"]["problems"] == result["problems"]
    (served_entry,) = manifest(service, drifter)["policies"]
    assert (served_entry["policy_id"], served_entry["overridden"]) == (infeasible, True)


def test_parts_of_the_cycle_no_window_covers_are_named(service):
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    base = window_body(copy.deepcopy(channel_spec()["windows"][0]))
    windows = {
        "all-day": {"kind": "time_of_day", "start": 7200.0, "end": 21600.0},  # 02:00–06:00
        "late": {"kind": "time_of_day", "start": 28800.0, "end": 79200.0},  # 08:00–22:00
        "phase": {"kind": "tidal_phase", "start": 90.0, "end": 180.0},
    }
    for name, validity in windows.items():
        body = {**base, "name": name, "validity": validity}
        if name == "all-day":
            r = service.as_("planner").put(f"{API}/missions/{mid}/windows/all-day", json=body)
        else:
            r = service.as_("planner").post(f"{API}/missions/{mid}/windows", json=body)
        assert r.status_code in (200, 201), r.text
        add_policy(service, mid, name, "only")
    result = check(service, mid)
    assert result["uncovered"] == [
        {"kind": "time_of_day", "start": 21600.0, "end": 28800.0},
        {"kind": "time_of_day", "start": 79200.0, "end": 7200.0},  # wraps past midnight
        {"kind": "tidal_phase", "start": 180.0, "end": 90.0},
    ]
    assert [p["message"] for p in result["problems"]] == [
        "the cycle is not covered from 06:00 to 08:00 UTC",
        "the cycle is not covered from 22:00 to 02:00 UTC",
        "the cycle is not covered from 180° to 90° of tidal phase",
    ]
    assert {p["kind"] for p in result["problems"]} == {"uncovered"}
    r = publish(service, mid)
    assert r.status_code == 409
    assert r.json()["detail"] == (
        "mission 'channel' was not published: the cycle is not covered from 06:00 to 08:00 UTC "
        "or from 22:00 to 02:00 UTC or from 180° to 90° of tidal phase; add windows for the "
        'uncovered parts, or publish with an override that gives a reason ({"override": '
        '{"reason": "..."}})'
    )
    r = publish(service, mid, override={"reason": "night runs are not planned"})
    assert r.status_code == 201, r.text
    assert [p["kind"] for p in r.json()["override"]["problems"]] == ["uncovered"] * 3


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ({"override": {"reason": ""}}, "override.reason: String should have at least 1 character"),
        ({"override": {"reason": " \t "}}, "override.reason: String should have at least 1 character"),
        ({"override": {"reason": "x" * 100_000}}, "override.reason: String should have at most 500 characters"),
        ({"override": {"reason": 42}}, "override.reason: Input should be a valid string"),
        ({"override": {"reason": ["why"]}}, "override.reason: Input should be a valid string"),
        ({"override": {}}, "override.reason: Field required"),
        ({"override": "because"}, "override: Input should be a valid dictionary"),
        ({"override": True}, "override: Input should be a valid dictionary"),
        ({"override": {"reason": "line one\nline two"}}, "override.reason: String should match pattern"),
        ({"override": {"reason": "nul\x00byte"}}, "override.reason: String should match pattern"),
        ({"override": {"reason": "\x1b[31mred\x1b[0m"}}, "override.reason: String should match pattern"),
        ({"override": {"reason": "ok", "by": "admin"}}, "override.by: Extra inputs are not permitted"),
        ({"override": {"reason": "ok"}, "dry_run": True}, "dry_run: Extra inputs are not permitted"),
        (["override"], "body: Input should be a valid dictionary"),
    ],
)  # fmt: skip
def test_malformed_override_bodies_are_refused(service, body, expected):
    mission = create_channel_mission(service.as_("planner"))
    mid = mission["id"]
    add_policy(service, mid, "all-day", "only", dict(FEASIBLE))  # uncertified: needs one
    r = service.as_("planner").post(f"{API}/missions/{mid}/publish", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["detail"].startswith(expected), r.json()["detail"]
    assert counts(service) == (0, 0)


def test_a_body_that_is_not_json_is_refused(service):
    mid = create_channel_mission(service.as_("planner"))["id"]
    r = service.as_("planner").post(
        f"{API}/missions/{mid}/publish", content=b'{"override": {"reason": "x"',
        headers={"content-type": "application/json"},
    )  # fmt: skip
    assert r.status_code in (400, 422) and "JSON" in r.json()["detail"], r.text
    assert counts(service) == (0, 0)


def test_a_mission_without_windows_has_nothing_to_check(service):
    r = service.as_("planner").post(
        f"{API}/missions", json=mission_body(channel_spec(), name="bare")
    )
    assert r.status_code == 201, r.text
    mid = r.json()["id"]
    result = check(service, mid)
    assert (result["ready"], result["blocked"], result["entries"], result["problems"]) == (
        False, True, [], [],
    )  # fmt: skip
    assert result["refusal"] == (
        "mission 'bare' has no tidal window or no path choice: nothing to publish"
    )
    r = publish(service, mid, override={"reason": "try"})
    assert r.status_code == 409 and r.json()["detail"] == result["refusal"]


CYCLE = 360.0
bound = st.integers(0, 359).map(float)


def contains(start: float, end: float, value: float) -> bool:
    """``start ≤ value < end`` on the cycle, wrapping when ``end < start`` (docs/policy-format.md)."""
    return start == end or (value - start) % CYCLE < (end - start) % CYCLE


@given(st.lists(st.tuples(bound, bound), min_size=1, max_size=6))
def test_uncovered_is_the_complement_of_the_windows(ranges):
    """Every point of the cycle (on a 0.5° lattice) is in some window or in exactly one
    uncovered part, and no two parts touch (they would be one)."""
    gaps = uncovered(ranges, CYCLE)
    assert all(start != end and Validity("tidal_phase", start, end) for start, end in gaps)
    for step in range(720):
        value = step / 2
        covered = any(contains(start, end, value) for start, end in ranges)
        inside = [gap for gap in gaps if contains(*gap, value)]
        assert len(inside) == (0 if covered else 1), (value, gaps)
    assert not {end for _, end in gaps} & {start for start, _ in gaps}
