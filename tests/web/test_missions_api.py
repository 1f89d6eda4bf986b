"""Missions, regions, path choices and tidal windows through the API, on SQLite and PostgreSQL."""

import copy

from tests.support.webtools import channel_spec, create_channel_mission, mission_body, window_body

API = "/api/v1"


def test_mission_round_trip(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    assert mission["epsg"] == 32610 and mission["utm_zone"] == "10N"
    grid = mission["grid"]
    assert grid["cells"] == grid["nx"] * grid["ny"] > 1000
    base = f"{API}/missions/{mission['id']}"
    regions = client.get(f"{base}/regions").json()
    assert [f["properties"]["label"] for f in regions["features"]] == ["R1", "C"]
    assert [c["name"] for c in client.get(f"{base}/path-choices").json()] == ["only"]
    windows = client.get(f"{base}/windows").json()
    assert windows[0]["validity"]["kind"] == "time_of_day"
    listed = service.as_("viewer").get(f"{API}/missions").json()
    assert [m["name"] for m in listed] == ["channel"]


def test_patch_recomputes_grid_and_checks_speeds(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    r = client.patch(base, json={"resolution_m": mission["resolution_m"] * 2})
    assert r.status_code == 200
    assert r.json()["grid"]["cells"] < mission["grid"]["cells"] / 3
    r = client.patch(base, json={"b_max": 1.0})
    assert r.status_code == 422
    assert "b_max" in r.json()["detail"] and "a_max" in r.json()["detail"]
    assert client.get(base).json()["b_max"] == mission["b_max"]


def test_model_error_is_stored_and_checked_against_the_speeds(service):
    """The model error (m/s) defaults to 0, is stored and echoed, and must leave the drifter
    faster than wind plus model error (b̄ + δ < ā); a refused change leaves the mission as it
    was."""
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    assert mission["model_error"] == 0.0
    r = client.patch(base, json={"model_error": mission["a_max"] - mission["b_max"] + 0.01})
    assert r.status_code == 422
    assert "model_error" in r.json()["detail"] and "a_max" in r.json()["detail"]
    for bad in ("-0.01", "null", "true", "1e999", '"fast"'):
        body = f'{{"model_error": {bad}}}'
        r = client.patch(base, content=body, headers={"content-type": "application/json"})
        assert r.status_code == 422, bad
        assert "model_error" in str(r.json()["detail"]), bad
    assert client.get(base).json()["model_error"] == 0.0
    r = client.patch(base, json={"model_error": 0.05})
    assert r.status_code == 200 and r.json()["model_error"] == 0.05
    assert client.get(base).json()["model_error"] == 0.05


def test_bad_missions_are_refused_with_reasons(service):
    client = service.as_("planner")
    spec = channel_spec()
    cases = [
        (mission_body(spec, a_max=0.1, b_max=0.2), 422, "b_max"),
        (mission_body(spec, resolution_m=0.01), 422, "cells"),
        (mission_body(spec, water={"type": "Polygon", "coordinates": [[[0, 0], [1, 1]]]}), 422,
         "water"),
        (mission_body(spec, water={"type": "FeatureCollection"}), 422, "features"),
        (mission_body(spec, name=""), 422, "name: String should have at least 1 character"),
        (mission_body(spec, title="a\x00b"), 422, "title"),
        ({**mission_body(spec), "surprise": 1}, 422, None),
    ]  # fmt: skip
    for body, code, word in cases:
        r = client.post(f"{API}/missions", json=body)
        assert r.status_code == code, (body.get("name"), r.text)
        if word:
            assert word in str(r.json()["detail"]), r.text
    assert client.get(f"{API}/missions").json() == []


def test_duplicate_names_conflict(service):
    client = service.as_("planner")
    create_channel_mission(client)
    r = client.post(f"{API}/missions", json=mission_body(channel_spec(), name="channel"))
    assert r.status_code == 409 and "channel" in r.json()["detail"]


def test_region_outside_water_and_dropped_region(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    regions = copy.deepcopy(channel_spec()["mission"]["regions"])
    far = copy.deepcopy(regions["features"][1])
    far["properties"] = {"label": "R9"}
    far["geometry"]["coordinates"] = [
        [[x + 0.05, y] for x, y in ring] for ring in far["geometry"]["coordinates"]
    ]
    regions["features"].append(far)
    r = client.put(f"{base}/regions", json=regions)
    assert r.status_code == 422 and "R9" in r.json()["detail"]
    assert "outside the water" in r.json()["detail"]
    # Dropping C, which path choice 'channel' uses, is refused; nothing changes.
    only_banks = {"type": "FeatureCollection", "features": regions["features"][:1]}
    r = client.put(f"{base}/regions", json=only_banks)
    assert r.status_code == 409 and "'only'" in r.json()["detail"]
    assert len(client.get(f"{base}/regions").json()["features"]) == 2


def test_malformed_geojson_names_the_feature(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    bad = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}}]}
    r = client.put(f"{base}/regions", json=bad)
    assert r.status_code == 422 and "feature 0" in r.json()["detail"]
    r = client.put(
        f"{base}/regions", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert r.status_code == 422


def test_control_characters_in_labels_are_refused(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    regions = copy.deepcopy(channel_spec()["mission"]["regions"])
    regions["features"][1]["properties"]["label"] = "C\x00"
    r = client.put(f"{API}/missions/{mission['id']}/regions", json=regions)
    assert r.status_code == 422 and "control characters" in r.json()["detail"]


def test_path_choice_with_unknown_region(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    r = client.post(f"{base}/path-choices", json={"name": "x", "shore": ["R1"], "center": ["R7"]})
    assert r.status_code == 422 and "R7" in r.json()["detail"]
    r = client.post(f"{base}/path-choices", json={"name": "only", "shore": [], "center": ["C"]})
    assert r.status_code == 409


def test_window_with_bank_outside_reach(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    window = window_body(channel_spec()["windows"][0])
    window["name"] = "far"
    window["flow"]["banks"][0]["position"] = [-100.0, 10.0]
    r = client.post(f"{base}/windows", json=window)
    assert r.status_code == 422 and "outside the modelled reach" in r.json()["detail"]
    window["validity"]["start"] = 90000
    r = client.post(f"{base}/windows", json=window)
    assert r.status_code == 422 and "validity.start must be a finite number" in r.json()["detail"]
    assert [w["name"] for w in client.get(f"{base}/windows").json()] == ["all-day"]


def test_unknown_ids_are_404(service):
    client = service.as_("planner")
    for path in ("/missions/999", "/missions/999/regions", "/jobs/5", "/policies/7",
                 "/drifters/3", "/drifters/3/manifest", "/missions/999/windows"):  # fmt: skip
        r = client.get(API + path)
        assert r.status_code == 404, path
        assert "999" in r.json()["detail"] or "no " in r.json()["detail"]


def test_delete_mission_cascades(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    assert client.delete(f"{API}/missions/{mission['id']}").status_code == 204
    assert client.get(f"{API}/missions/{mission['id']}").status_code == 404


def test_window_depth_model_is_optional_stored_and_checked(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    (plain,) = client.get(f"{base}/windows").json()
    assert "depth_model" not in plain["flow"]  # uniform depth: stored (and hashed) as before
    window = window_body(channel_spec()["windows"][0])
    window["name"] = "null"
    window["flow"]["depth_model"] = None
    r = client.post(f"{base}/windows", json=window)
    assert r.status_code == 201 and "depth_model" not in r.json()["flow"], r.text
    window["name"] = "deep"
    window["flow"]["depth_model"] = {"kind": "channel", "bank_depth": 0.5}
    r = client.post(f"{base}/windows", json=window)
    assert r.status_code == 201, r.text
    assert r.json()["flow"]["depth_model"] == {"kind": "channel", "bank_depth": 0.5,
                                                "bend_shift": 1.0}  # fmt: skip
    cases = [
        ({"kind": "channel", "bank_depth": 99.0}, "depth_model: bank_depth must be > 0 m and at most"),
        ({"kind": "channel", "bank_depth": 0.0}, "flow.synthetic.depth_model.channel.bank_depth must be"),
        ({"kind": "channel", "bank_depth": 1, "bend_shift": 1e9},
         "flow.synthetic.depth_model.channel.bend_shift must be a finite number"),
        ({"kind": "bathymetry", "bank_depth": 1.0}, "depth_model: Input tag 'bathymetry'"),
        ({"kind": "channel", "bank_depth": 1.0, "points": []}, "points"),
    ]  # fmt: skip
    for model, words in cases:
        window["name"] = "bad"
        window["flow"]["depth_model"] = model
        r = client.post(f"{base}/windows", json=window)
        assert r.status_code == 422 and words in r.json()["detail"], (model, r.text)
    names = [w["name"] for w in client.get(f"{base}/windows").json()]
    assert sorted(names) == ["all-day", "deep", "null"]


def test_window_depth_points_are_stored_and_oversized_lists_refused(service):
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}"
    spec = channel_spec()
    window = window_body(spec["windows"][0])
    lon, lat = window["flow"]["banks"][0]["position"]
    ring = spec["mission"]["water"]["geometry"]["coordinates"][0]
    centre = [sum(c[0] for c in ring[:-1]) / (len(ring) - 1),
              sum(c[1] for c in ring[:-1]) / (len(ring) - 1)]  # fmt: skip
    window["name"] = "surveyed"
    points = [{"position": centre, "depth": 3.5}, {"position": [lon, lat], "depth": 1.5}]
    window["flow"]["depth_model"] = {"kind": "points", "points": points}
    r = client.post(f"{base}/windows", json=window)
    assert r.status_code == 201, r.text
    assert r.json()["flow"]["depth_model"] == {"kind": "points", "points": points}
    cases = [
        ([{"position": centre, "depth": 1.0}] * 5001, "flow.synthetic.depth_model.points"),
        ([], "flow.synthetic.depth_model.points"),
        ([{"position": centre, "depth": 0.0}],
         "flow.synthetic.depth_model.points.points.0.depth must be a finite number of metres"),
        ([{"position": [0.0, 0.0], "depth": 2.0}], "depth point 0 (0.0, 0.0) lies outside"),
    ]  # fmt: skip
    for points, words in cases:
        window["name"] = "bad"
        window["flow"]["depth_model"] = {"kind": "points", "points": points}
        r = client.post(f"{base}/windows", json=window)
        assert r.status_code == 422 and words in r.json()["detail"], (len(points), r.text[:300])
    assert sorted(w["name"] for w in client.get(f"{base}/windows").json()) == [
        "all-day", "surveyed"]  # fmt: skip


def test_tidal_epoch_is_an_iso_utc_instant_stored_in_z_form(service):
    """The mission's tidal reference (instant of M2 phase 0°) defaults to the UNIX epoch, is
    given back in the Z form, and a time without an offset or no time at all is refused."""
    client = service.as_("planner")
    spec = channel_spec()
    body = {k: v for k, v in mission_body(spec).items() if k != "tidal_epoch"}
    r = client.post(f"{API}/missions", json=body)
    assert r.status_code == 201, r.text
    base = f"{API}/missions/{r.json()['id']}"
    assert r.json()["tidal_epoch"] == "1970-01-01T00:00:00Z"
    r = client.patch(base, json={"tidal_epoch": "2026-12-01T03:30:00-02:00"})
    assert r.status_code == 200 and r.json()["tidal_epoch"] == "2026-12-01T05:30:00Z"
    for bad, words in (
        ("2026-12-01T03:30:00", "no UTC offset"),
        ("high water", "ISO-8601"),
        ("x" * 41, "40"),
        (12.0, "string"),
    ):
        r = client.patch(base, json={"tidal_epoch": bad})
        assert r.status_code == 422, bad
        assert "tidal_epoch" in str(r.json()["detail"]) and words in str(r.json()["detail"]), bad
    assert client.get(base).json()["tidal_epoch"] == "2026-12-01T05:30:00Z"


def test_window_phase_is_in_degrees(service):
    """A synthetic flow's phase is degrees of the M2 cycle in [0, 360): 180 is accepted (a
    fraction of a cycle would have refused it) and 360 is not."""
    client = service.as_("planner")
    mission = create_channel_mission(client)
    base = f"{API}/missions/{mission['id']}/windows"
    window = window_body(channel_spec()["windows"][0])
    window["flow"]["phase"] = 180.0
    r = client.put(f"{base}/{window['name']}", json=window)
    assert r.status_code == 200, r.text
    assert r.json()["flow"]["phase"] == 180.0
    for bad in (360.0, -1.0):
        window["flow"]["phase"] = bad
        r = client.put(f"{base}/{window['name']}", json=window)
        assert r.status_code == 422, bad
        assert "phase" in str(r.json()["detail"]) and "degrees" in str(r.json()["detail"]), bad
