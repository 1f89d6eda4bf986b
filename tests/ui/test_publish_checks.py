"""The planner never lets an outdated policy go out silently: after a tidal window is edited
(tidal amplitude raised), its policies are marked outdated in the Solve, Results and Publish
steps, and the Publish step lists the problems the server refuses the set for and publishes
only with an override and its reason, which the publication list then shows."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect

from tests.support.uitools import open_step, screenshot

OUTDATED = "outdated — inputs changed since this solve"


@pytest.fixture(scope="module")
def demo_id(ui_server) -> int:
    missions = ui_server.client.get("/missions").raise_for_status().json()
    return next(m["id"] for m in missions if m["name"] == "demo")


@pytest.fixture
def ebb(ui_server, demo_id):
    """The demo's ebb window as it was; put back afterwards (the other tests use the demo's
    policies, which are current again once it is)."""
    windows = ui_server.client.get(f"/missions/{demo_id}/windows").raise_for_status().json()
    window = next(w for w in windows if w["name"] == "ebb")
    yield window
    body = {k: window[k] for k in ("name", "validity", "flow")}
    ui_server.client.put(f"/missions/{demo_id}/windows/ebb", json=body).raise_for_status()


def job_row(page, title: str):
    """The Solve step's row of exactly this window × path choice (not a longer name that
    holds it)."""
    exact = page.locator(".dn-job-title", has_text=re.compile(f"^{re.escape(title)}$"))
    return page.locator("li.dn-job").filter(has=exact)


def test_an_edited_window_is_marked_outdated_and_publishes_only_with_an_override(
    ui_server, page, demo_id, ebb, artifacts_dir
):
    ui_server.wait_solved()
    open_step(page, ui_server, demo_id, "windows")
    panel = page.get_by_role("tabpanel")
    panel.get_by_role("button", name="Edit ebb").click()
    amplitude = panel.get_by_label("Tidal amplitude", exact=True)
    expect(amplitude).to_have_value(str(int(ebb["flow"]["tidal_amplitude"])))
    amplitude.fill(str(ebb["flow"]["tidal_amplitude"] + 10))
    panel.get_by_role("button", name="Save window").click()
    panel.get_by_text("Window ebb saved.").wait_for()

    # Solve: the finished ebb jobs are outdated, the others are not.
    page.get_by_role("tab", name="Solve").click()
    for choice in ("main", "side"):
        flag = job_row(page, f"ebb × {choice}").locator("[data-flag=outdated]")
        expect(flag).to_have_text(OUTDATED)
    expect(job_row(page, "falling × main").locator("[data-flag=outdated]")).to_have_count(0)

    # Results: the mark is on the ebb policy, not on another window's.
    page.get_by_role("tab", name="Results").click()
    panel = page.get_by_role("tabpanel")
    panel.get_by_label("Path choice", exact=True).select_option("main")
    panel.get_by_label("Window", exact=True).select_option("ebb")
    mark = panel.locator(".dn-policy-info [data-flag=outdated]")
    expect(mark).to_have_text(OUTDATED)
    panel.get_by_label("Window", exact=True).select_option("low")
    expect(panel.locator(".dn-policy-info dd").first).to_contain_text("#")
    expect(mark).to_have_count(0)

    # Publish: the problems are the server's, and the button waits for an override.
    page.get_by_role("tab", name="Publish").click()
    panel = page.get_by_role("tabpanel")
    check = ui_server.client.get(f"/missions/{demo_id}/publication-check").raise_for_status()
    check = check.json()
    outdated = [p for p in check["problems"] if p["kind"] == "outdated"]
    assert {(p["window"], p["path_choice"]) for p in outdated} == {("ebb", "main"), ("ebb", "side")}
    problems = panel.get_by_role("list", name="Publication problems").get_by_role("listitem")
    expect(problems).to_have_text([p["message"] for p in check["problems"]])
    for choice in ("main", "side"):
        row = panel.locator(f"tr[data-pair='ebb/{choice}']")
        expect(row.locator("[data-flag=outdated]")).to_have_text(OUTDATED)
    expect(panel.locator("tr[data-pair='low/main'] [data-flag=outdated]")).to_have_count(0)
    publish = panel.get_by_role("button", name="Publish policy set")
    expect(publish).to_be_disabled()
    panel.get_by_label("Publish despite these problems").check()
    expect(publish).to_be_disabled()  # not without a reason
    reason = "ebb amplitude raised for the spring tide; re-solve after launch"
    panel.get_by_label("Reason for the override").fill(reason)
    expect(publish).to_be_enabled()
    screenshot(page, artifacts_dir, "planner-publish-override")
    before = ui_server.client.get(f"/missions/{demo_id}/publications").raise_for_status().json()
    publish.click()
    panel.get_by_text(re.compile(r"Published #\d+: 8 policies under an override")).wait_for()

    pubs = ui_server.client.get(f"/missions/{demo_id}/publications").raise_for_status().json()
    newest = max(pubs, key=lambda p: p["id"])
    assert len(pubs) == len(before) + 1
    assert newest["override"]["reason"] == reason and newest["override"]["by"] == "local-admin"
    assert newest["override"]["problems"] == check["problems"]
    shown = panel.locator(f"li[data-publication='{newest['id']}']")
    expect(shown.get_by_test_id("override-reason")).to_contain_text(f"“{reason}”")
    listed = shown.get_by_role("list", name=f"Problems overridden by publication #{newest['id']}")
    expect(listed.get_by_role("listitem")).to_have_text([p["message"] for p in check["problems"]])
    expect(panel.get_by_label("Publish despite these problems")).not_to_be_checked()
