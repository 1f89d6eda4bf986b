"""The Results step's margins per policy set (issue 12) in a real Chromium against the real
server: the design margins from the mission's values, and a robustness margin measured on
request from the launch line picked in the Simulate step."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect

from tests.support.uitools import open_step, screenshot, upstream_row


@pytest.fixture(scope="module")
def demo(ui_server) -> dict:
    missions = ui_server.client.get("/missions").raise_for_status().json()
    return next(m for m in missions if m["name"] == "demo")


def speed(x: float) -> str:
    """A speed as the planner writes the mission's values: 0.15, 0.3, 1."""
    return f"{round(x, 3):g}"


def test_measure_the_robustness_margin_of_a_window(ui_server, page, demo, artifacts_dir):
    ui_server.wait_solved()
    open_step(page, ui_server, demo["id"], "results")
    panel = page.get_by_role("tabpanel")
    card = panel.get_by_test_id("margins")
    # the design margins, from the mission's values
    push = demo["a_push"] + demo["model_error"]
    advantage = demo["a_max"] - demo["b_max"] - demo["model_error"]
    expect(card.get_by_test_id("design-push")).to_have_text(
        f"{speed(push)} m/s (ā_push {speed(demo['a_push'])} + δ {speed(demo['model_error'])})"
    )
    expect(card.get_by_test_id("design-advantage")).to_contain_text(f"{speed(advantage)} m/s (ā ")
    # no launch line yet: nothing to measure from, and the card says so
    measure = card.get_by_role("button", name="Measure margin of ebb")
    expect(measure).to_be_disabled()
    expect(card.get_by_test_id("margin-blocked")).to_contain_text("Pick a launch line")

    card.get_by_role("button", name="Go to Simulate").click()
    page.get_by_role("tab", name="Simulate", selected=True).wait_for()
    page.get_by_role("button", name="Pick launch line on the map").click()
    _, row = upstream_row(page)
    page.mouse.click(*row[1])  # just inside both banks of the upstream channel
    page.mouse.click(*row[-2])
    expect(page.get_by_test_id("launch-line")).to_contain_text("Launch line from")

    page.get_by_role("tab", name="Results").click()
    card = page.get_by_role("tabpanel").get_by_test_id("margins")
    measure = card.get_by_role("button", name="Measure margin of ebb")
    expect(measure).to_be_enabled()
    expect(card.get_by_test_id("margin-ebb")).to_have_text("not measured")
    measure.click()
    # busy: said in the row, and no second measurement can start meanwhile
    expect(card.get_by_test_id("margin-ebb")).to_contain_text("Measuring…")
    for button in card.get_by_role("button", name=re.compile("^Measure margin of ")).all():
        expect(button).to_be_disabled()
    cell = card.get_by_test_id("margin-ebb")
    # the margin or the server's refusal, whichever comes (~8 rollouts of 10 drifters on a
    # loaded 2-core machine)
    cell.locator("[data-testid=margin-text], [role=alert]").wait_for(timeout=600_000)
    text = cell.get_by_test_id("margin-text")
    assert text.count() == 1, cell.inner_text()
    design = re.escape(f"(design b̄ {speed(demo['b_max'])} m/s)")
    expect(text).to_have_text(
        re.compile(rf"^(at least )?\d+(\.\d{{3}})? m/s worst-case wind {design}$")
    )
    expect(card.get_by_test_id("margin-ebb")).to_contain_text("Measured with main #")
    expect(measure).to_be_enabled()
    card.scroll_into_view_if_needed()
    screenshot(page, artifacts_dir, "planner-margins")
