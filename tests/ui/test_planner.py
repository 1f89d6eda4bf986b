"""The mission planner in a real Chromium against a real server: draw a region with the mouse
and find it saved through the API; define a path choice by ticking boxes; run a solve and watch
its progress reach 100 % and the heatmap and danger/target lines appear; simulate a fleet from
a launch line picked on the map and see the trajectories. Screenshots go to the artifacts."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from pathlib import Path

import pytest
from playwright.sync_api import expect

from tests.support.uitools import ROOT, TABLET, open_app, open_step, poll, screenshot, upstream_row

DOCS = ROOT / "docs" / "screenshots"
WEST = {"name": "west", "shore": ["R1", "R4", "R5"], "center": ["R3", "R6"]}


@pytest.fixture(scope="module")
def demo_id(ui_server) -> int:
    missions = ui_server.client.get("/missions").raise_for_status().json()
    return next(m["id"] for m in missions if m["name"] == "demo")


@pytest.fixture(scope="module")
def west(ui_server, demo_id):
    """The path choice this module defines; deleted afterwards (other tests use the demo)."""
    yield WEST
    ui_server.client.delete(f"/missions/{demo_id}/path-choices/{WEST['name']}")


@pytest.fixture
def original_regions(ui_server, demo_id):
    """The demo's regions before a test draws on them; put back afterwards."""
    regions = ui_server.client.get(f"/missions/{demo_id}/regions").raise_for_status().json()
    yield regions
    ui_server.client.put(f"/missions/{demo_id}/regions", json=regions).raise_for_status()


def keep(path: Path, name: str) -> None:
    """With ``DRIFTNAV_README_SHOTS=1``, copy a screenshot into docs/screenshots for the README
    (a plain test run leaves the tracked files alone)."""
    if os.environ.get("DRIFTNAV_README_SHOTS") == "1":
        DOCS.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, DOCS / f"{name}.png")


def bbox(geometry) -> list[float]:
    """[west, south, east, north] of a GeoJSON (Multi)Polygon."""
    flat = json.dumps(geometry["coordinates"]).replace("[", "").replace("]", "").split(",")
    lon, lat = [float(v) for v in flat[0::2]], [float(v) for v in flat[1::2]]
    return [min(lon), min(lat), max(lon), max(lat)]


def field_error(page, label: str, scope: str = "tabpanel") -> str:
    """The message shown next to the field labelled ``label`` (its aria-describedby line)."""
    field = page.get_by_role(scope).get_by_label(label, exact=True)
    return field.evaluate(
        """f => f.getAttribute('aria-describedby').split(' ').map(id => document.getElementById(id))
              .filter(e => e && e.classList.contains('dn-field-error') && !e.hidden)
              .map(e => e.textContent).join(' ')"""
    )


def test_mission_parameters_are_checked_next_to_the_field(ui_server, page, demo_id):
    before = ui_server.client.get(f"/missions/{demo_id}").raise_for_status().json()
    open_step(page, ui_server, demo_id, "mission")
    # no tile server here: the plain map still has a metric scale and live coordinates
    assert page.locator(".leaflet-tile").count() == 0
    assert page.locator(".leaflet-control-scale-line").inner_text().endswith(" m")
    _, row = upstream_row(page)
    page.mouse.move(*row[0])
    coords = page.get_by_test_id("cursor-coords")
    poll(lambda: "° N" in coords.inner_text() and "° W" in coords.inner_text(), 5, "no coordinates")
    panel = page.get_by_role("tabpanel")
    panel.get_by_label("Disturbance b̄", exact=True).fill("0.5")
    panel.get_by_label("Grid resolution", exact=True).fill("0.5")
    panel.get_by_role("button", name="Save mission").click()
    panel.get_by_text("Fix the fields marked in red.").wait_for()
    assert "must be below ā" in field_error(page, "Disturbance b̄")
    assert "more than the server's limit" in field_error(page, "Grid resolution")
    assert panel.get_by_label("Disturbance b̄", exact=True).get_attribute("aria-invalid") == "true"
    after = ui_server.client.get(f"/missions/{demo_id}").raise_for_status().json()
    assert after["b_max"] == before["b_max"] and after["updated_at"] == before["updated_at"]


def test_a_new_mission_shows_the_servers_refusal_next_to_the_outline(
    ui_server, page, page_watch, tmp_path
):
    bowtie = {
        "type": "Polygon",
        "coordinates": [
            [
                [-121.52, 38.24],
                [-121.51, 38.25],
                [-121.51, 38.24],
                [-121.52, 38.25],
                [-121.52, 38.24],
            ]
        ],
    }
    outline = tmp_path / "bowtie.geojson"
    outline.write_text(json.dumps(bowtie))
    open_app(page, ui_server, "/missions/new")
    page.get_by_text("No river yet.").wait_for()
    page.get_by_label("Mission name").fill("bowtie")
    page.locator("#dn-water-file").set_input_files(outline)
    page.get_by_text("Water outline from bowtie.geojson.").wait_for()
    page.get_by_role("button", name="Create mission").click()
    page.get_by_text("encloses no area").first.wait_for()
    names = [m["name"] for m in ui_server.client.get("/missions").raise_for_status().json()]
    assert "bowtie" not in names
    # a good outline: the mission is created and the planner moves on to drawing regions
    box = [[-121.522, 38.240], [-121.519, 38.240], [-121.519, 38.246], [-121.522, 38.246]]
    outline.write_text(json.dumps({"type": "Polygon", "coordinates": [[*box, box[0]]]}))
    page.locator("#dn-water-file").set_input_files(outline)
    page.get_by_label("Mission name").fill("demo")  # taken: said next to the name
    page.get_by_role("button", name="Create mission").click()
    page.get_by_text("a mission named 'demo' exists already").first.wait_for()
    assert "exists already" in field_error(page, "Mission name", scope="complementary")
    page.get_by_label("Mission name").fill("bowtie")
    page.get_by_role("button", name="Create mission").click()
    page.get_by_role("tab", name="Regions", selected=True).wait_for()
    missions = ui_server.client.get("/missions").raise_for_status().json()
    created = next(m for m in missions if m["name"] == "bowtie")
    try:
        assert f"#/missions/{created['id']}/plan/regions" in page.url
        assert page.get_by_label("Mission", exact=True).input_value() == str(created["id"])
        assert created["grid"]["cells"] < 20_000
    finally:
        # Leave the planner first: its requests for the new mission (the publication check)
        # would otherwise meet a 404 once it is deleted (failed once in a fresh-clone CI).
        page.goto("about:blank")
        ui_server.client.delete(f"/missions/{created['id']}").raise_for_status()
    # Chromium logs every 4xx response as a console error; these were the point of the test
    refused = [
        e
        for e in page_watch.console_errors
        if (" 422 " in e or " 409 " in e) and e.endswith("/api/v1/missions)")
    ]
    assert len(refused) == 2, page_watch.console_errors
    for e in refused:
        page_watch.console_errors.remove(e)


def test_draw_a_region_with_the_mouse_and_save_it(ui_server, page, demo_id, original_regions):
    before = {f["properties"]["label"] for f in original_regions["features"]}
    open_step(page, ui_server, demo_id, "regions")
    assert "token" not in page.url  # moved into storage, out of the address bar and history
    assert page.evaluate("localStorage.getItem('driftnav.token')") == ui_server.token
    y, row = upstream_row(page)
    x = row[len(row) // 2][0]
    page.get_by_title("Draw Polygons").click()
    corners = [(x - 14, y - 14), (x + 14, y - 14), (x + 14, y + 14), (x - 14, y + 14)]
    for cx, cy in corners:
        page.mouse.click(cx, cy)
    page.mouse.click(*corners[0])  # back on the first vertex closes the polygon
    label = page.get_by_label("Label of R7")
    label.wait_for()
    label.fill("R7 <b>gauge</b>")  # operators' text is shown as text, never as markup
    label.press("Enter")
    page.get_by_role("button", name="Save regions").click()
    page.get_by_text("Saved 7 regions.").wait_for()

    saved = ui_server.client.get(f"/missions/{demo_id}/regions").raise_for_status().json()
    labels = {f["properties"]["label"] for f in saved["features"]}
    assert labels == before | {"R7 <b>gauge</b>"}
    drawn = next(f for f in saved["features"] if f["properties"]["label"] == "R7 <b>gauge</b>")
    assert drawn["geometry"]["type"] == "Polygon"
    assert len(drawn["geometry"]["coordinates"][0]) == 5  # four corners, closed
    tips = page.locator(".dn-region-label")
    assert "R7 <b>gauge</b>" in tips.all_inner_texts()
    assert page.locator(".dn-region-label b").count() == 0
    # the old regions came back unchanged (labels and properties kept)
    old = {f["properties"]["label"]: f for f in original_regions["features"]}
    for f in saved["features"]:
        if f["properties"]["label"] in old:
            assert f["properties"] == old[f["properties"]["label"]]["properties"]


def screen_of(page):
    """lon/lat → screen pixel, read from the map's own cursor readout at two far-apart points
    (Web Mercator is linear to well under a pixel over the demo's 1.5 km)."""
    box = page.get_by_role("region", name="Map").bounding_box()
    coords = page.get_by_test_id("cursor-coords")
    probes = []
    for fx, fy in ((0.2, 0.2), (0.8, 0.85)):
        x, y = box["x"] + fx * box["width"], box["y"] + fy * box["height"]
        page.mouse.move(x, y)
        m = re.fullmatch(r"([\d.]+)° ([NS])\s+([\d.]+)° ([EW])", coords.inner_text().strip())
        assert m, coords.inner_text()
        lat = float(m[1]) * (1 if m[2] == "N" else -1)
        lon = float(m[3]) * (1 if m[4] == "E" else -1)
        probes.append((x, y, lon, lat))
    (x1, y1, lon1, lat1), (x2, y2, lon2, lat2) = probes
    return lambda lon, lat: (
        x1 + (lon - lon1) * (x2 - x1) / (lon2 - lon1),
        y1 + (lat - lat1) * (y2 - y1) / (lat2 - lat1),
    )


def test_new_vertices_snap_to_an_existing_region(ui_server, page, demo_id, original_regions):
    r6 = next(f for f in original_regions["features"] if f["properties"]["label"] == "R6")
    ring = r6["geometry"]["coordinates"][0]
    corner = min(ring, key=lambda p: p[0] + p[1])  # R6's south-west corner
    open_step(page, ui_server, demo_id, "regions")
    to_screen = screen_of(page)
    x, y = to_screen(*corner)
    page.get_by_title("Draw Polygons").click()
    points = [(x - 6, y + 5), (x - 50, y + 10), (x - 40, y + 50)]  # first one 8 px off the corner
    for px, py in points:
        page.mouse.move(px, py, steps=3)
        page.mouse.click(px, py)
    page.mouse.click(*points[0])
    page.get_by_label("Label of R7").wait_for()
    page.get_by_role("button", name="Save regions").click()
    page.get_by_text("Saved 7 regions.").wait_for()
    saved = ui_server.client.get(f"/missions/{demo_id}/regions").raise_for_status().json()
    r7 = next(f for f in saved["features"] if f["properties"]["label"] == "R7")
    first = r7["geometry"]["coordinates"][0]
    assert any(p == pytest.approx(corner, abs=2e-7) for p in first), (corner, first)


def test_move_a_region_with_the_drag_tool(ui_server, page, demo_id, original_regions):
    lon, lat, d = -121.5199, 38.2455, 0.0006
    square = [[lon - d, lat - d], [lon + d, lat - d], [lon + d, lat + d], [lon - d, lat + d]]
    r7 = {
        "type": "Feature",
        "properties": {"label": "R7"},
        "geometry": {"type": "Polygon", "coordinates": [[*square, square[0]]]},
    }
    fc = {**original_regions, "features": [*original_regions["features"], r7]}
    ui_server.client.put(f"/missions/{demo_id}/regions", json=fc).raise_for_status()
    open_step(page, ui_server, demo_id, "regions")
    tip = page.locator(".dn-region-label", has_text="R7").bounding_box()
    x, y = (
        tip["x"] + tip["width"] / 2,
        tip["y"] + tip["height"] / 2,
    )  # the label lets clicks through
    page.get_by_title("Drag Layers").click()
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 20, y, steps=4)
    page.mouse.move(x + 40, y, steps=4)
    page.mouse.up()
    page.get_by_title("Drag Layers").click()  # leave drag mode
    page.get_by_text("Unsaved changes.").wait_for()
    page.get_by_role("button", name="Save regions").click()
    page.get_by_text("Saved 7 regions.").wait_for()
    saved = ui_server.client.get(f"/missions/{demo_id}/regions").raise_for_status().json()
    moved = next(f for f in saved["features"] if f["properties"]["label"] == "R7")
    west, south, east, north = bbox(moved["geometry"])
    assert west > lon - d + 1e-5 and east > lon + d + 1e-5  # it went east …
    assert south == pytest.approx(lat - d, abs=2e-6) and north == pytest.approx(lat + d, abs=2e-6)
    assert east - west == pytest.approx(2 * d, abs=2e-6)  # … in one piece


def test_regions_round_trip_through_kml(ui_server, page, demo_id, original_regions, tmp_path):
    open_step(page, ui_server, demo_id, "regions")
    with page.expect_download() as download:
        page.get_by_role("button", name="Export KML").click()
    kml = tmp_path / "regions.kml"
    download.value.save_as(kml)
    assert kml.read_text().count("<Placemark>") == len(original_regions["features"])
    page.on("dialog", lambda dialog: dialog.accept())  # "Replace all 6 regions …?"
    page.locator("#dn-import-kml").set_input_files(kml)
    page.get_by_text("Imported and saved 6 region(s) from regions.kml.").wait_for()
    saved = ui_server.client.get(f"/missions/{demo_id}/regions").raise_for_status().json()
    by_label = {f["properties"]["label"]: f["geometry"] for f in saved["features"]}
    for f in original_regions["features"]:
        got = by_label[f["properties"]["label"]]
        assert got["type"] == f["geometry"]["type"]
        assert bbox(got) == pytest.approx(bbox(f["geometry"]), abs=1e-6)
    # deleting from the list and discarding leaves the server's copy alone
    page.get_by_role("button", name="Delete R2").click()
    assert page.get_by_label("Label of R2").count() == 0
    page.get_by_text("Unsaved changes.").wait_for()
    page.get_by_role("button", name="Discard changes").click()
    page.get_by_label("Label of R2").wait_for()


def test_regions_round_trip_through_geojson(ui_server, page, demo_id, original_regions, tmp_path):
    open_step(page, ui_server, demo_id, "regions")
    with page.expect_download() as download:
        page.get_by_role("button", name="Export GeoJSON").click()
    path = tmp_path / "regions.geojson"
    download.value.save_as(path)
    exported = json.loads(path.read_text())
    assert [f["properties"] for f in exported["features"]] == [
        f["properties"] for f in original_regions["features"]
    ]
    page.locator("#dn-import-geojson").set_input_files(path)
    page.get_by_text("Imported 6 region(s) from regions.geojson").wait_for()
    page.get_by_role("button", name="Save regions").click()  # an import is saved by the operator
    page.get_by_text("Saved 6 regions.").wait_for()
    saved = ui_server.client.get(f"/missions/{demo_id}/regions").raise_for_status().json()
    assert saved == original_regions


def test_add_a_tidal_window_and_preview_its_flow(ui_server, page, demo_id):
    open_step(page, ui_server, demo_id, "windows")
    panel = page.get_by_role("tabpanel")
    page.get_by_test_id("flow-legend").wait_for()  # the first window's current is shown
    panel.get_by_label("Window name").fill("dusk")
    panel.get_by_label("Valid from").fill("20:00")
    panel.get_by_label("Valid until").fill("22:30")
    panel.get_by_label("Tidal phase", exact=True).fill("360")
    panel.get_by_role("button", name="Add window").click()
    assert "at least 0, below 360" in field_error(page, "Tidal phase")
    panel.get_by_label("Tidal phase", exact=True).fill("216")
    panel.get_by_role("button", name="Add window").click()
    try:
        panel.get_by_text("Window dusk saved.").wait_for()
        panel.get_by_role("button", name="Hide flow of dusk").wait_for()
        assert "Current, dusk (m/s)" in page.get_by_test_id("flow-legend").inner_text()
        windows = ui_server.client.get(f"/missions/{demo_id}/windows").raise_for_status().json()
        dusk = next(w for w in windows if w["name"] == "dusk")
        assert dusk["validity"] == {"kind": "time_of_day", "start": 72000.0, "end": 81000.0}
        assert dusk["flow"]["kind"] == "synthetic" and dusk["flow"]["phase"] == 216.0
        assert len(dusk["flow"]["banks"]) == 3  # copied from the first synthetic window
    finally:
        ui_server.client.delete(f"/missions/{demo_id}/windows/dusk")


def test_a_window_from_an_uploaded_csv_current(ui_server, page, demo_id, tmp_path):
    arrows = ui_server.client.get(
        f"/missions/{demo_id}/windows/ebb/flow", params={"max_arrows": 1500}
    ).raise_for_status()
    # the arrows sit inside the water: the reach's corners (still water) close the hull
    reach = ui_server.client.get(f"/missions/{demo_id}").raise_for_status().json()["reach"]
    corners = [f"{lon},{lat},0,0" for lon, lat in reach["geometry"]["coordinates"][0][:4]]
    csv = tmp_path / "ebb-points.csv"
    lines = ["lon,lat,u,v"] + [
        "{},{},{},{}".format(
            *f["geometry"]["coordinates"], f["properties"]["u"], f["properties"]["v"]
        )
        for f in arrows.json()["features"]
    ]
    csv.write_text("\n".join(lines + corners) + "\n")
    open_step(page, ui_server, demo_id, "windows")
    panel = page.get_by_role("tabpanel")
    panel.get_by_label("Window name").fill("from-csv")
    panel.get_by_label("Valid from").fill("06:00")
    panel.get_by_label("Valid until").fill("07:00")
    panel.get_by_label("Flow source").select_option("file")
    page.locator("#dn-flow-upload").set_input_files(csv)
    panel.get_by_text("ebb-points.csv stored (csv).").wait_for()
    assert "ebb-points.csv" in panel.get_by_label("Flow file").inner_text()
    panel.get_by_role("button", name="Add window").click()
    try:
        panel.get_by_text("Window from-csv saved.").wait_for()
        panel.get_by_role("button", name="Hide flow of from-csv").wait_for(timeout=60_000)
        windows = ui_server.client.get(f"/missions/{demo_id}/windows").raise_for_status().json()
        window = next(w for w in windows if w["name"] == "from-csv")
        assert window["flow"]["kind"] == "file"
        files = ui_server.client.get(f"/missions/{demo_id}/flow-files").raise_for_status().json()
        assert window["flow"]["flow_file_id"] in {f["id"] for f in files}
    finally:
        ui_server.client.delete(f"/missions/{demo_id}/windows/from-csv")


def test_a_failed_solve_shows_its_message_and_retries(ui_server, page, demo_id, tmp_path, request):
    """A flow file missing from the data directory fails the job (after its attempts); put
    back, Retry runs it to the end."""
    arrows = ui_server.client.get(
        f"/missions/{demo_id}/windows/low/flow", params={"max_arrows": 1500}
    ).raise_for_status()
    reach = ui_server.client.get(f"/missions/{demo_id}").raise_for_status().json()["reach"]
    rows = ["v,u,lat,lon"] + [
        f"{f['properties']['v']},{f['properties']['u']},{lat},{lon}"
        for f in arrows.json()["features"]
        for lon, lat in [f["geometry"]["coordinates"]]
    ]
    rows += [f"0,0,{lat},{lon}" for lon, lat in reach["geometry"]["coordinates"][0][:4]]
    upload = (
        ui_server.client.post(
            f"/missions/{demo_id}/flow-files",
            files={"file": ("low-points.csv", "\n".join(rows) + "\n", "text/csv")},
        )
        .raise_for_status()
        .json()
    )
    window = {
        "name": "fragile",
        "validity": {"kind": "time_of_day", "start": 3600, "end": 7200},
        "flow": {"kind": "file", "flow_file_id": upload["id"]},
    }
    ui_server.client.post(f"/missions/{demo_id}/windows", json=window).raise_for_status()
    request.addfinalizer(lambda: ui_server.client.delete(f"/missions/{demo_id}/windows/fragile"))
    blob = Path(ui_server.server.tmp) / "data" / "blobs" / "flows" / upload["sha256"]
    assert blob.is_file(), blob
    hidden = blob.with_name(blob.name + ".hidden")
    blob.rename(hidden)
    try:
        open_step(page, ui_server, demo_id, "solve")
        windows = page.get_by_role("group", name="Windows to solve")
        paths = page.get_by_role("group", name="Path choices to solve")
        windows.get_by_role("checkbox", name="fragile (window)", exact=True).wait_for()
        for box in windows.get_by_role("checkbox").all() + paths.get_by_role("checkbox").all():
            box.uncheck()
        windows.get_by_role("checkbox", name="fragile (window)", exact=True).check()
        paths.get_by_role("checkbox", name="main (path choice)", exact=True).check()
        page.get_by_role("button", name="Run solves").click()
        row = page.locator("li.dn-job", has_text="fragile × main")
        row.get_by_text("failed", exact=True).wait_for(timeout=60_000)
        assert "gave up after" in row.locator(".dn-job-error").inner_text()
    finally:
        hidden.rename(blob)
    row.get_by_role("button", name="Retry fragile × main").click()
    bar = page.get_by_role("progressbar", name="Progress of fragile × main")
    poll(lambda: bar.get_attribute("aria-valuetext") == "100 %", 180, "the retry did not finish")
    row.get_by_text("successful", exact=True).wait_for()
    assert row.locator(".dn-job-error").count() == 0


def test_define_a_path_choice_by_ticking_regions(ui_server, page, demo_id, west):
    open_step(page, ui_server, demo_id, "paths")
    page.get_by_role("tab", name="Paths").focus()  # the steps answer the arrow keys
    page.keyboard.press("ArrowLeft")
    page.get_by_role("tab", name="Regions", selected=True).wait_for()
    page.keyboard.press("ArrowRight")
    page.get_by_role("tab", name="Paths", selected=True).wait_for()
    page.get_by_label("New path choice").fill(WEST["name"])
    page.get_by_role("button", name="Add path choice").click()
    for region in WEST["shore"]:
        page.get_by_label(f"west: {region} is shore").check()
    page.get_by_label("west: R6 is centre").check()
    # ticking centre for a shore region moves it: R3 stays clear of both until ticked
    page.get_by_label("west: R3 is shore").check()
    page.get_by_label("west: R3 is centre").check()
    assert not page.get_by_label("west: R3 is shore").is_checked()
    page.get_by_role("button", name="Save path choices").click()
    page.get_by_text("Saved 1 path choice.").wait_for()

    choices = ui_server.client.get(f"/missions/{demo_id}/path-choices").raise_for_status().json()
    west = next(c for c in choices if c["name"] == WEST["name"])
    assert sorted(west["shore"]) == WEST["shore"] and sorted(west["center"]) == WEST["center"]


def test_solve_shows_progress_then_heatmap_and_contours(
    ui_server, page, demo_id, west, artifacts_dir
):
    choices = ui_server.client.get(f"/missions/{demo_id}/path-choices").raise_for_status().json()
    if not any(c["name"] == WEST["name"] for c in choices):
        ui_server.client.post(f"/missions/{demo_id}/path-choices", json=WEST).raise_for_status()
    ui_server.wait_solved()  # the demo's own solves first: one worker
    open_step(page, ui_server, demo_id, "solve")
    windows = page.get_by_role("group", name="Windows to solve")
    paths = page.get_by_role("group", name="Path choices to solve")
    windows.get_by_text("ebb", exact=True).wait_for()
    for box in windows.get_by_role("checkbox").all():
        box.uncheck()
    for box in paths.get_by_role("checkbox").all():
        box.uncheck()
    windows.get_by_role("checkbox", name="ebb (window)", exact=True).check()
    paths.get_by_role("checkbox", name="west (path choice)", exact=True).check()
    page.get_by_role("button", name="Run solves").click()
    page.get_by_text("Queued 1 job").wait_for()

    bar = page.get_by_role("progressbar", name="Progress of ebb × west")
    seen = set()

    def done():
        seen.add(int(bar.get_attribute("value") or 0))
        return "100 %" in (bar.get_attribute("aria-valuetext") or "")

    poll(done, 300, f"the ebb × west solve did not reach 100 % (saw {sorted(seen)})", 0.25)
    row = page.locator("li.dn-job", has=bar)
    row.get_by_text("successful").wait_for()
    jobs = ui_server.client.get("/jobs", params={"mission_id": demo_id}).raise_for_status().json()
    job = next(j for j in jobs if (j["window"], j["path_choice"]) == ("ebb", "west"))
    assert job["status"] == "successful" and job["progress"] == 100 and job["policy_id"]

    row.get_by_role("link", name="Results of ebb × west").click()
    page.get_by_role("tab", name="Results", selected=True).wait_for()
    panel = page.get_by_role("tabpanel")
    assert panel.get_by_label("Window", exact=True).input_value() == "ebb"
    assert panel.get_by_label("Path choice", exact=True).input_value() == "west"
    heatmap = page.locator("img.dn-heatmap")
    heatmap.wait_for()
    poll(lambda: heatmap.evaluate("i => i.complete && i.naturalWidth > 0"), 20, "no heatmap")
    box = heatmap.bounding_box()
    assert box and box["width"] > 100 and box["height"] > 100
    page.locator("path.dn-contour--danger").first.wait_for()
    page.locator("path.dn-contour--target").first.wait_for()
    # The panel reports what the API's feasibility report says; failing cells are listed
    # and drawn.
    policy = ui_server.client.get(f"/policies/{job['policy_id']}").raise_for_status().json()
    report = policy["feasibility"]
    feasibility = panel.get_by_test_id("feasibility").inner_text()
    if report["ok"]:
        assert feasibility == "every entry cell can reach the centre in time"
    else:
        assert feasibility.startswith(f"{report['failing_cells']:,} of {report['entry_cells']:,}")
        panel.get_by_role("table", name="Worst failing cells").wait_for()
        assert page.locator("path.leaflet-interactive[stroke='#ff2fb3']").count() > 0
    legend = page.get_by_test_id("results-legend")
    vmax = policy["preview"]["scales"]["v_center"][1]  # the solve's horizon
    scale = legend.get_by_role(
        "img", name=f"V_center: colour scale from 0 to {vmax:g} s", exact=True
    )
    expect(scale).to_be_visible()

    # the hover readout answers for a point in the water
    _, row_points = upstream_row(page)
    page.mouse.move(*row_points[len(row_points) // 2])
    readout = page.get_by_test_id("readout-v-center")
    readout.wait_for()
    assert readout.inner_text().strip()
    page.wait_for_timeout(400)
    shot = screenshot(page, artifacts_dir, "planner-results")
    keep(shot, "planner-results")

    panel.get_by_label("V_shore", exact=True).check()
    poll(lambda: "V_shore (s)" in legend.inner_text(), 10, "the legend did not switch")
    with page.expect_download() as download:
        panel.get_by_role("button", name="Download policy file").click()
    policy = ui_server.client.get(f"/policies/{job['policy_id']}").raise_for_status().json()
    assert Path(download.value.path()).stat().st_size == policy["size"]
    assert download.value.suggested_filename == "demo-ebb-west.dnp"

    # heading arrows: drawn on the arrows pane's canvas, over the water only
    panel.get_by_label("Heading arrows").check()
    inked = """() => {
      const c = document.querySelector('.leaflet-arrows-pane canvas');
      if (!c) return 0;
      const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
      return n;
    }"""
    poll(lambda: page.evaluate(inked) > 2000, 20, "no heading arrows were drawn")


def map_centre(page) -> tuple[float, float]:
    """(lat, lon) under the pointer moved to the centre of the map, as its readout gives it."""
    box = page.locator(".leaflet-container").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x + 1, y)  # a pointer that does not move reads nothing new
    page.mouse.move(x, y)
    text = page.get_by_test_id("cursor-coords").inner_text()
    lat, ns, lon, ew = re.fullmatch(r"([\d.]+)° ([NS])\s+([\d.]+)° ([EW])", text.strip()).groups()
    return float(lat) * (1 if ns == "N" else -1), float(lon) * (1 if ew == "E" else -1)


def test_results_show_the_certificate_failing_places_and_cut_off_water(ui_server, page, demo_id):
    """The demo's ebb x main policy (from the session's own solves): the certificate card says
    what the API's certificate says, its failing places are listed by region and each one's
    button centres the map on it, and its cut-off water is a layer of its own."""
    ui_server.wait_solved()
    policies = ui_server.client.get(f"/missions/{demo_id}/policies").raise_for_status().json()
    policy = max(
        (p for p in policies if (p["window"], p["path_choice"]) == ("ebb", "main")),
        key=lambda p: p["id"],
    )
    report = policy["feasibility"]
    cert = report["certificate"]
    assert report["places"] and report["cut_off_cells"] > 0  # what this test is about
    open_step(page, ui_server, demo_id, "results")
    panel = page.get_by_role("tabpanel")
    panel.get_by_label("Window", exact=True).select_option("ebb")
    panel.get_by_label("Path choice", exact=True).select_option("main")
    expect(page.get_by_text(f"ebb × main: policy #{policy['id']}.")).to_be_visible()

    card = panel.get_by_test_id("certificate")
    expect(card.get_by_test_id("certificate-state")).to_have_text(
        "passed" if cert["ok"] else "failed"
    )
    for key, field in (
        ("cells-checked", "cells_checked"),
        ("violations", "violations_before_repair"),
        ("repaired", "repaired_cells"),
        ("beachable", "beachable_outside_danger"),
    ):
        expect(card.get_by_test_id(f"certificate-{key}")).to_have_text(f"{cert[field]:,}")
    expect(card.get_by_test_id("certificate-worst-excess")).to_have_text(
        f"{cert['worst_excess_s']:.1f} s"
    )
    expect(card.get_by_test_id("certificate-text")).to_contain_text(
        f"checked against {cert['strategies']} push strategies pushing at "
        f"{cert['push_m_s']:.2f} m/s integrated in the current from {cert['cells_checked']:,} cells"
    )
    expect(panel.get_by_test_id("feasibility-unreachable")).to_have_text(
        re.compile(f"^{report['unreachable_cells']:,} failing cells?$")
    )
    expect(panel.get_by_test_id("feasibility-cut-off")).to_contain_text(
        f"{report['cut_off_cells']:,} cells of safe water"
    )

    cut_off = page.locator("path.dn-cut-off")
    cut_off.first.wait_for()
    expect(page.locator("path.dn-contour--cut_off")).to_have_count(0)  # not a contour line
    toggle = panel.get_by_label("Cut-off water")
    toggle.uncheck()
    expect(cut_off).to_have_count(0)
    toggle.check()
    cut_off.first.wait_for()

    places = panel.get_by_role("table", name="Failing places").locator("tbody tr")
    expect(places).to_have_count(len(report["places"]))
    expect(places.locator("th")).to_have_text([p["region"] for p in report["places"]])
    for n in (1,):  # the last place can sit where the map's bounds stop it centring there
        place = report["places"][n - 1]
        name = f"Show failing place {n} near {place['region']} on the map"
        panel.get_by_role("button", name=name).click()
        poll(  # within 2 m (the readout's 5 decimals are ~1 m; a pixel ~0.5 m at zoom 18)
            lambda at=(place["lat"], place["lon"]): math.dist(map_centre(page), at) < 2e-5,
            10,
            f"the map did not centre on failing place {n} at {place['lat']}, {place['lon']}",
        )


def test_simulate_a_fleet_from_a_launch_line(ui_server, page, demo_id, artifacts_dir):
    ui_server.wait_solved()
    open_step(page, ui_server, demo_id, "simulate")
    panel = page.get_by_role("tabpanel")
    panel.get_by_label("Window", exact=True).select_option("ebb")
    page.get_by_role("button", name="Pick launch line on the map").click()
    _, row = upstream_row(page)
    west, east = row[1], row[-2]  # just inside both banks of the upstream channel
    page.mouse.click(*west)
    page.mouse.click(*east)
    assert page.get_by_test_id("launch-line").inner_text().startswith("Launch line from")
    page.get_by_label("Drifters on main").fill("4")
    page.get_by_label("Drifters on side").fill("3")
    for other in page.get_by_label("Drifters on").all():
        if other.get_attribute("name") not in ("counts.main", "counts.side"):
            other.fill("0")
    # Stress options (issue 12): a malformed one is named before anything is sent, then a
    # longer control period and more GPS noise, with the robustness margin bisected.
    panel.locator("summary", has_text="Options").click()
    period = panel.get_by_label("Control period")
    period.fill("0.1")
    page.get_by_role("button", name="Run simulation").click()
    expect(period).to_have_attribute("aria-invalid", "true")
    expect(
        panel.get_by_role("alert").filter(has_text="Control period must be between 0.5")
    ).to_have_count(2)  # the field's and the status line
    period.fill("10")
    panel.get_by_label("GPS sigma").fill("5")
    panel.get_by_label("Find the robustness margin").check()
    page.get_by_role("button", name="Run simulation").click()
    page.get_by_text("7 drifters simulated").wait_for(timeout=300_000)
    settings = page.get_by_test_id("simulation-settings").inner_text()
    assert "GPS sigma 5 m, control period 10 s" in settings and "design b̄ 0.1" in settings
    assert page.get_by_test_id("robustness-margin").inner_text().startswith("Robustness margin: ")
    assert "m/s" in page.get_by_test_id("robustness-margin").inner_text()

    drift = page.locator("path.dn-track--drift")
    assert drift.count() > 0
    table = page.get_by_role("table", name="Simulation metrics")
    assert "Reached their branch" in table.inner_text()
    assert "passive drift" in table.inner_text()
    actuated = page.locator("path.dn-track--actuate")
    if actuated.count():  # actuated legs are drawn apart: solid and thicker
        style = actuated.first.evaluate(
            "p => [p.getAttribute('stroke-dasharray'), +p.getAttribute('stroke-width')]"
        )
        drift_style = drift.first.evaluate(
            "p => [p.getAttribute('stroke-dasharray'), +p.getAttribute('stroke-width')]"
        )
        assert style[0] is None and drift_style[0] and style[1] > drift_style[1]
    page.wait_for_timeout(300)
    shot = screenshot(page, artifacts_dir, "planner-simulation")
    keep(shot, "planner-simulation")


def test_the_planner_on_a_tablet(ui_server, new_page, demo_id, artifacts_dir):
    page = new_page(TABLET)
    open_step(page, ui_server, demo_id, "results")
    page.locator("img.dn-heatmap").wait_for()
    page.wait_for_timeout(400)
    shot = screenshot(page, artifacts_dir, "planner-tablet", full_page=False)
    keep(shot, "planner-tablet")
    tabs = page.get_by_role("tablist", name="Planning steps")
    assert tabs.bounding_box()["y"] > page.get_by_role("region", name="Map").bounding_box()["y"]


def test_publish_the_policy_set_and_assign_a_drifter(ui_server, page, demo_id):
    ui_server.client.delete(f"/missions/{demo_id}/path-choices/{WEST['name']}")  # unsolved pairs
    ui_server.wait_solved()
    open_step(page, ui_server, demo_id, "publish")
    panel = page.get_by_role("tabpanel")
    # What the page says is the server's check: ready once the solves are certified, else
    # the problems, and publishing needs an override (tests/ui/test_publish_checks.py).
    check = ui_server.client.get(f"/missions/{demo_id}/publication-check").raise_for_status()
    check = check.json()
    assert not check["blocked"], check["refusal"]
    if check["ready"]:
        panel.get_by_text("All 8 policies are ready").wait_for()
    else:
        problems = panel.get_by_role("list", name="Publication problems").get_by_role("listitem")
        problems.first.wait_for()
        assert problems.all_inner_texts() == [p["message"] for p in check["problems"]]
        panel.get_by_label("Publish despite these problems").check()
        panel.get_by_label("Reason for the override").fill("demo set, certification pending")
    panel.get_by_role("button", name="Publish policy set").click()
    panel.get_by_text("Published #").wait_for()
    pubs = ui_server.client.get(f"/missions/{demo_id}/publications").raise_for_status().json()
    newest = max(pubs, key=lambda p: p["id"])
    assert len(newest["entries"]) == 8
    assert f"Publication #{newest['id']}" in panel.get_by_test_id("publication").inner_text()

    panel.get_by_label("New drifter", exact=True).fill("ui-planner-1")
    panel.get_by_label("Path choice of the new drifter").select_option("main")
    panel.get_by_role("button", name="Register").click()
    panel.get_by_text("ui-planner-1's device secret (shown once)").wait_for()
    select = panel.get_by_label("Path choice of ui-planner-1", exact=True)
    select.select_option("side")
    panel.get_by_text("ui-planner-1 now follows side.").wait_for()
    drifters = ui_server.client.get("/drifters").raise_for_status().json()
    mine = next(d for d in drifters if d["name"] == "ui-planner-1")
    try:
        assert (mine["mission_id"], mine["path_choice"]) == (demo_id, "side")
        manifest = ui_server.client.get(f"/drifters/{mine['id']}/manifest").raise_for_status()
        assert {p["policy_id"] for p in manifest.json()["policies"]} <= {
            e["policy_id"] for e in newest["entries"] if e["path_choice"] == "side"
        }
    finally:
        ui_server.client.delete(f"/drifters/{mine['id']}")


def test_sign_in_with_a_pasted_token_and_see_a_viewer_refused(ui_server, page, page_watch, demo_id):
    page.goto(f"{ui_server.base_url}/#/missions/{demo_id}/plan/regions")
    box = page.get_by_label("Operator token")
    box.fill("dn_not-a-real-token")
    page.get_by_role("button", name="Sign in").click()
    page.get_by_text("That token is unknown or revoked.").wait_for()
    viewer = ui_server.client.post("/tokens", json={"name": "ui-viewer", "role": "viewer"})
    token = viewer.raise_for_status().json()
    try:
        box.fill(f"Bearer {token['token']}")
        page.get_by_role("button", name="Sign in").click()
        page.get_by_role("tab", name="Regions", selected=True).wait_for()
        assert "#token" not in page.url
        page.get_by_role("button", name="Delete R2").click()
        page.get_by_role("button", name="Save regions").click()
        refusal = page.get_by_text("Not allowed with this token: this needs the planner role")
        refusal.first.wait_for()
    finally:
        ui_server.client.delete(f"/tokens/{token['id']}")
    # Chromium logs the 401 and the 403 as console errors; both were the point of this test
    expected = [e for e in page_watch.console_errors if " 401 " in e or " 403 " in e]
    assert len(expected) == 2, page_watch.console_errors
    for e in expected:
        page_watch.console_errors.remove(e)
