"""The live dashboard against a real server and the drifter emulator: markers appear and move
without a reload, a provoked alert shows up and leaves when acknowledged.

The emulator (``driftnav emulate``, a subprocess) drives a handful of drifters through the
demo fork at a high speedup; their fixes reach the page over the server-sent-event stream. The
alert is a policy mismatch: a drifter registered here posts a fix that names a policy the
manifest does not serve, which the server's event deriver turns into an event at once
(a stale alert would need ten minutes of silence). A second test resets the stream's first
connections and checks that the page reconnects and keeps following the fleet.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from datetime import UTC, datetime, timedelta

import httpx
import pytest

from tests.support.uitools import ROOT, open_app, poll, screenshot

DRIFTERS = {"main": 3, "side": 3}
SPEEDUP = 60.0
DURATION_S = 2700.0  # emulated; the demo's drifters leave the reach well before
MARKERS = '[data-testid="drifter-marker"][data-name^="ui-"]'


@pytest.fixture(scope="module")
def demo(ui_server):
    ui_server.wait_solved()
    missions = ui_server.client.get("/missions").raise_for_status().json()
    return next(m for m in missions if m["name"] == "demo")


@pytest.fixture
def emulator(ui_server, tmp_path):
    """``driftnav emulate`` against the server, in the background; yields the process."""
    log = tmp_path / "emulator.log"
    argv = [sys.executable, "-m", "app.cli", "emulate", "--url", ui_server.base_url,
            "--token", ui_server.token, "--mission", "demo", "--prefix", "ui-",
            "--speedup", str(SPEEDUP), "--duration", str(DURATION_S), "--post-interval", "0.5",
            "--sync-interval", "3600", "--json"]  # fmt: skip
    for name, count in DRIFTERS.items():
        argv += ["--assign", f"{name}={count}"]
    with log.open("wb") as out:
        process = subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
    process.log = log
    try:
        yield process
    finally:
        if process.poll() is None:
            process.terminate()
            process.wait(timeout=30)


def positions(page) -> dict[str, tuple[float, float]]:
    found = page.eval_on_selector_all(
        MARKERS, "els => els.map(e => [e.dataset.name, +e.dataset.lat, +e.dataset.lon])"
    )
    return {name: (lat, lon) for name, lat, lon in found}


def rogue_fix(ui_server, demo, near: tuple[float, float]) -> tuple[int, str]:
    """Register a drifter and post one fix naming a policy nobody serves; returns its id and
    the hash it reported."""
    r = ui_server.client.post(
        "/drifters", json={"name": "rogue-1", "mission_id": demo["id"], "path_choice": "main"}
    )
    assert r.status_code == 201, r.text
    drifter = r.json()
    wrong = "0badc0de" * 2
    fix = {"t": (datetime.now(UTC) - timedelta(seconds=1)).isoformat(), "lat": near[0],
           "lon": near[1], "mode": "drift", "seq": 0, "policy_sha": wrong, "battery_v": 11.9}  # fmt: skip
    r = httpx.post(
        f"{ui_server.base_url}/api/v1/telemetry",
        json=[fix],
        headers={"Authorization": f"Bearer {drifter['token']}"},
        timeout=30,
    )
    assert r.status_code == 200 and r.json()["accepted"] == 1, r.text
    return drifter["id"], wrong


def test_the_dashboard_follows_the_fleet_live(ui_server, demo, emulator, page, artifacts_dir):
    open_app(page, ui_server, f"/missions/{demo['id']}/fleet")
    page.get_by_test_id("dashboard").wait_for()
    page.wait_for_selector('[data-testid="stream-state"][data-state="live"]', timeout=15_000)
    page.evaluate("window.__sameDocument = true")  # gone if the page reloads

    # The emulated drifters register after the page loaded; their first fixes bring them in.
    total = sum(DRIFTERS.values())
    poll(lambda: len(positions(page)) == total or emulator.poll() is not None, 90,
         f"{total} drifter markers did not appear")  # fmt: skip
    seen = len(positions(page))
    assert emulator.poll() is None, (
        f"the emulator finished while the page showed {seen} of its {total} drifters:\n"
        + emulator.log.read_text()[-1500:]
    )
    first = positions(page)
    poll(
        lambda: (now := positions(page)) and sum(now[n] != first[n] for n in first) == total,
        30, f"the markers did not all move: {first}",
    )  # fmt: skip
    assert page.evaluate("window.__sameDocument") is True, "the page reloaded"
    # Each marker: a heading once it has moved, its controller mode, the age of its last fix.
    markers = page.eval_on_selector_all(
        MARKERS,
        "els => els.map(e => [e.dataset.heading, e.dataset.mode, "
        "e.querySelector('.dn-drifter-label').textContent, "
        "e.querySelector('svg').style.transform])",
    )
    for heading, mode, label, transform in markers:
        turned = re.fullmatch(r"rotate\(([\d.]+)deg\)", transform)
        assert heading and turned and float(turned[1]) == float(heading), (heading, transform)
        assert 0 <= float(heading) < 360 and mode in ("drift", "actuate")
        assert re.fullmatch(r"ui-\d{3} · (now|\d+ (s|min)|\d+ h \d\d min)", label), label
    assert page.locator(".leaflet-tracks-pane canvas").count() == 1
    counts = page.get_by_test_id("branch-counts").inner_text()
    assert "of 3 in main" in counts and "of 3 in side" in counts, counts

    # Detail of one drifter: battery, time actuated, policy in use, recent fixes.
    page.locator('[data-testid="drifter-list"] tr', has_text="ui-004").click()
    detail = page.get_by_test_id("drifter-detail")
    poll(lambda: detail.get_by_test_id("detail-policy").inner_text() not in ("", "—"), 20,
         "the detail panel shows no policy in use")  # fmt: skip
    assert detail.get_by_test_id("detail-battery").inner_text().endswith(" V")
    assert detail.get_by_test_id("detail-actuated").inner_text().endswith("%")
    assert detail.get_by_test_id("recent-fixes").locator("tbody tr").count() > 0
    # Its contours (danger red, target green) are drawn: Leaflet paths in the contours pane.
    page.wait_for_selector(".leaflet-contours-pane path", state="attached", timeout=20_000)
    strokes = page.eval_on_selector_all(
        ".leaflet-contours-pane path", "ps => ps.map(p => p.getAttribute('stroke'))"
    )
    assert {"#d62828", "#2a9d3f"} <= set(strokes), strokes  # danger red, target green

    # Provoke an alert and watch it arrive.
    rogue_id, wrong = rogue_fix(ui_server, demo, near=first["ui-001"])
    alert = page.locator('[data-testid="alert"][data-kind="policy_mismatch"]', has_text="rogue-1")
    alert.wait_for(timeout=30_000)
    assert wrong[:10] in alert.inner_text()
    assert page.evaluate("window.__sameDocument") is True
    page.wait_for_timeout(1500)  # let the tracks grow a little for the picture
    screenshot(page, artifacts_dir, "dashboard-live")

    event_id = int(alert.get_attribute("data-event-id"))
    alert.get_by_role("button", name="Acknowledge").click()
    alert.wait_for(state="detached", timeout=10_000)
    events = ui_server.client.get("/events", params={"drifter_id": rogue_id}).json()
    acknowledged = next(e for e in events if e["id"] == event_id)
    assert acknowledged["acknowledged_at"] is not None
    assert acknowledged["acknowledged_by"] == "local-admin"

    # The run ends; the dashboard holds every drifter's track to the end.
    assert emulator.wait(timeout=120) == 0, emulator.log.read_text()[-2000:]
    fleet = ui_server.client.get("/fleet", params={"mission_id": demo["id"]}).json()
    last = {d["name"]: (d["last_fix"]["lat"], d["last_fix"]["lon"]) for d in fleet}
    poll(lambda: all(positions(page)[n] == pytest.approx(last[n], abs=1e-6) for n in first), 20,
         "the markers do not show the last fixes")  # fmt: skip
    time.sleep(0.5)
    screenshot(page, artifacts_dir, "dashboard")  # docs/screenshots/dashboard.png is one of these

    # Zoomed in on one drifter, some are off the map; "Fleet" brings every marker back.
    area = page.get_by_test_id("fleet-map").bounding_box()

    def off_map() -> list[str]:
        rects = page.eval_on_selector_all(
            MARKERS, "els => els.map(e => [e.dataset.name, e.getBoundingClientRect().toJSON()])"
        )
        return [name for name, b in rects
                if not (area["x"] <= b["x"] and b["x"] + b["width"] <= area["x"] + area["width"]
                        and area["y"] <= b["y"] and b["y"] + b["height"] <= area["y"] + area["height"])]  # fmt: skip

    # One step at a time (a click during the zoom animation is lost), until some marker is off
    # the map: how far depends on how close together the fleet ended.
    for _ in range(8):
        page.locator(".leaflet-control-zoom-in").click()
        page.wait_for_timeout(500)
        if off_map():
            break
    assert off_map(), "zoomed in eight steps, every drifter is still on the map"
    page.get_by_role("button", name="Show the whole fleet").click()
    poll(lambda: off_map() == [], 5, "'Show the whole fleet' left drifters off the map")


def test_the_dashboard_reconnects_to_the_stream(ui_server, demo, page, page_watch):
    """The first two stream connections are reset; the page retries with backoff, goes live
    and then moves a drifter on the next fix, still without a reload."""
    import shapely

    water = ui_server.client.get(f"/missions/{demo['id']}").json()["water"]
    features = water.get("features") or [water]
    here = shapely.union_all(
        [shapely.geometry.shape(f.get("geometry", f)) for f in features]
    ).representative_point()
    r = ui_server.client.post(
        "/drifters", json={"name": "relink-1", "mission_id": demo["id"], "path_choice": "side"}
    )
    assert r.status_code == 201, r.text
    device = {"Authorization": f"Bearer {r.json()['token']}"}

    def post(seq: int, north_m: float) -> float:
        lat = here.y + north_m / 111_320.0
        fix = {"t": (datetime.now(UTC) - timedelta(seconds=2 - seq)).isoformat(), "lat": lat,
               "lon": here.x, "mode": "drift", "seq": seq, "battery_v": 12.0}  # fmt: skip
        url = f"{ui_server.base_url}/api/v1/telemetry"
        reply = httpx.post(url, json=[fix], headers=device, timeout=30)
        assert reply.status_code == 200 and reply.json()["accepted"] == 1, reply.text
        return lat

    post(0, 0.0)
    attempts = []

    def stream(route):
        attempts.append(route.request.headers.get("authorization"))
        if len(attempts) <= 2:
            route.abort("connectionreset")
        else:
            route.continue_()

    page.route("**/api/v1/stream", stream)
    open_app(page, ui_server, f"/missions/{demo['id']}/fleet")
    marker = page.locator('[data-testid="drifter-marker"][data-name="relink-1"]')
    marker.wait_for(timeout=20_000)
    page.wait_for_selector('[data-testid="stream-state"][data-state="live"]', timeout=20_000)
    page.evaluate("window.__sameDocument = true")
    assert len(attempts) == 3 and set(attempts) == {f"Bearer {ui_server.token}"}, attempts

    lat = post(1, 40.0)
    poll(lambda: float(marker.get_attribute("data-lat")) == pytest.approx(lat, abs=1e-6), 15,
         "the marker did not move to the fix posted after the reconnect")  # fmt: skip
    assert page.evaluate("window.__sameDocument") is True
    # The resets themselves show in the console as failed loads of the stream: expected here.
    reset = [m for m in page_watch.console_errors if "/api/v1/stream" in m]
    assert len(reset) <= 2
    page_watch.console_errors[:] = [m for m in page_watch.console_errors if m not in reset]
