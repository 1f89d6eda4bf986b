"""The planner and the dashboard fit a 1366×768 laptop and an 820×1180 tablet: no horizontal
scrolling, the map and the side panel both on screen (or reached by scrolling the page on
the tablet, where the panel goes under the map), and the main controls visible."""

from __future__ import annotations

import pytest

from tests.support.uitools import LAPTOP, TABLET, open_app, screenshot

SIZES = {"laptop": LAPTOP, "tablet": TABLET}

VIEWS = {
    # view: (route suffix, map region name, side panel name, controls that must be visible)
    "planner": ("plan", "Map", "Planner", [("tablist", "Planning steps")]),
    "dashboard": (
        "fleet",
        "Fleet map",
        "Fleet",
        [
            ("heading", "Alerts"),
            ("heading", "Branches"),
            ("button", "Show the whole fleet"),
            ("table", None),
        ],
    ),
}


@pytest.fixture(scope="module")
def demo_id(ui_server) -> int:
    missions = ui_server.client.get("/missions").raise_for_status().json()
    return next(m["id"] for m in missions if m["name"] == "demo")


def box(locator) -> dict[str, float]:
    b = locator.bounding_box()
    assert b is not None, f"{locator} is not rendered"
    return b


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("view", VIEWS)
def test_the_view_fits_the_screen(ui_server, new_page, artifacts_dir, demo_id, view, size):
    viewport = SIZES[size]
    page = new_page(viewport)
    route, map_name, panel_name, controls = VIEWS[view]
    open_app(page, ui_server, f"/missions/{demo_id}/{route}")
    the_map = page.get_by_role("region", name=map_name, exact=True)
    panel = page.get_by_role("complementary", name=panel_name, exact=True)
    the_map.wait_for()
    panel.wait_for()
    page.locator(".leaflet-control-zoom-in").first.wait_for()
    if view == "dashboard":  # the fleet has loaded
        page.wait_for_selector('[data-testid="branch-counts"]:not(:text-is("…"))')
    page.wait_for_timeout(300)  # layout settles (fonts, the map's first fit)

    widths = page.evaluate(
        "() => [document.documentElement.scrollWidth, document.body.scrollWidth, innerWidth]"
    )
    assert max(widths[:2]) <= widths[2], f"horizontal scrolling: {widths}"

    width, height = viewport["width"], viewport["height"]
    m = box(the_map)
    assert m["width"] >= 0.5 * width and m["height"] >= 300, m
    assert m["x"] >= 0 and m["x"] + m["width"] <= width + 0.5, m
    assert m["y"] < height and m["y"] + 100 < height, "the map starts below the first screen"

    p = box(panel)
    assert p["width"] >= 300 and p["x"] >= 0 and p["x"] + p["width"] <= width + 0.5, p
    overlap_x = min(m["x"] + m["width"], p["x"] + p["width"]) - max(m["x"], p["x"])
    overlap_y = min(m["y"] + m["height"], p["y"] + p["height"]) - max(m["y"], p["y"])
    assert overlap_x <= 1 or overlap_y <= 1, f"the panel covers the map: {m} {p}"
    if size == "laptop":  # side by side, both on the first screen
        assert p["x"] >= m["x"] + m["width"] - 1 and p["y"] < height
    screenshot(page, artifacts_dir, f"layout-{view}-{size}")

    for role, name in [("navigation", "Views"), *controls]:
        control = (page.get_by_role(role, name=name) if name else page.get_by_role(role)).first
        control.scroll_into_view_if_needed()
        assert control.is_visible(), f"{role} {name!r} is not visible"
        c = box(control)
        assert c["x"] >= 0 and c["x"] + c["width"] <= width + 0.5, (name, c)
    # Every part of the panel can be reached: its last element scrolls into view.
    last = panel.locator(":scope > *").last
    last.scroll_into_view_if_needed()
    b = box(last)
    assert 0 <= b["y"] < height, f"the end of the {panel_name} panel cannot be reached: {b}"
