"""The planner's map queries over HTTP, on both databases: flow arrows of a tidal window
(synthetic and uploaded), the hover readout and failing cells of a policy, and fleet
simulations from the map. Answers are checked against the core evaluated independently
(the same specs built again, the policy files downloaded and decoded). They run on the demo
as a first start seeds and solves it; the first test checks that it is seeded once and solved,
on each database."""

from __future__ import annotations

import itertools
import json
import math
import threading
import time

import numpy as np
import pytest
from pyproj import Transformer

from app.core.onboard import OnboardPolicy, grid_to_true_bearing
from app.core.planner import water_cells
from app.core.policy import MAX_PLACES
from app.core.scenarios import DEMO
from app.core.spec import build_mission, scenario_spec
from app.services import planner as planner_service
from tests.support.missions import ORIGIN
from tests.support.webtools import (
    channel_spec,
    create_channel_mission,
    start_service,
    wait_for_jobs,
)

API = "/api/v1"
LAUNCH = DEMO.launch["geometry"]["coordinates"][:2]
_TO_LONLAT = Transformer.from_crs(32610, 4326, always_xy=True)  # the channel's UTM zone


def demo_mission_id(service) -> int:
    (mission,) = service.as_("viewer").get(f"{API}/missions").json()
    return mission["id"]


def demo_policies(service) -> dict[tuple[str, str], dict]:
    client = service.as_("viewer")
    policies = client.get(f"{API}/missions/{demo_mission_id(service)}/policies").json()
    return {(p["window"], p["path_choice"]): p for p in policies}


def decoded(service, policy) -> OnboardPolicy:
    r = service.as_("viewer").get(policy["url"])
    assert r.status_code == 200
    return OnboardPolicy.decode(r.content)


def nearest_cells(grid, features):
    lon = np.array([f["geometry"]["coordinates"][0] for f in features])
    lat = np.array([f["geometry"]["coordinates"][1] for f in features])
    row, col = grid.fractional_index(*grid.from_lonlat(lon, lat))
    assert np.abs(row - np.rint(row)).max() < 0.01 and np.abs(col - np.rint(col)).max() < 0.01
    return np.rint(row).astype(int), np.rint(col).astype(int)


def check_arrows(out, core_mission, max_arrows):
    """The arrows lie on water cells and carry the independently built field there."""
    window = core_mission.windows[0]
    grid = core_mission.grid
    features = out["features"]
    assert out["type"] == "FeatureCollection" and 1 <= len(features) <= max_arrows
    row, col = nearest_cells(grid, features)
    assert water_cells(core_mission)[row, col].all()
    speed = np.hypot(window.u[row, col], window.v[row, col])
    got = np.array([f["properties"]["speed"] for f in features])
    np.testing.assert_allclose(got, speed, rtol=1e-9, atol=1e-12)
    for f, j, i in zip(features, row, col, strict=True):
        p = f["properties"]
        assert math.hypot(p["u"], p["v"]) == pytest.approx(p["speed"], rel=1e-9, abs=1e-12)
        if p["speed"] > 0:
            lon, lat = f["geometry"]["coordinates"]
            bearing = grid_to_true_bearing(window.u[j, i], window.v[j, i], lon, lat, grid.epsg)
            assert abs((p["bearing_deg"] - bearing + 180) % 360 - 180) < 1e-6
    return row, col


# -- the demo, seeded on first start ---------------------------------------------------------


def test_the_demo_is_seeded_once_and_solved(solved_demo, tmp_path):
    client = solved_demo.as_("viewer")
    (mission,) = client.get(f"{API}/missions").json()
    assert mission["name"] == "demo"
    jobs = client.get(f"{API}/jobs", params={"mission_id": mission["id"]}).json()
    assert len(jobs) == 8 and {j["status"] for j in jobs} == {"successful"}  # 4 windows × 2
    assert len(demo_policies(solved_demo)) == 8
    # Another start on the same database (a restart, or a second API process) seeds nothing.
    again = start_service(solved_demo.settings.database_url, tmp_path / "data", seed_demo=True)
    try:
        assert [m["id"] for m in again.as_("viewer").get(f"{API}/missions").json()] == [
            mission["id"]
        ]
        assert len(again.as_("viewer").get(f"{API}/jobs").json()) == 8
    finally:
        again.stop()


# -- flow arrows --------------------------------------------------------------------------


def test_flow_arrows_of_the_demo_windows(solved_demo):
    client = solved_demo.as_("viewer")
    mission_id = demo_mission_id(solved_demo)
    spec = scenario_spec(DEMO)
    for window in spec["windows"]:
        core = build_mission(spec["mission"], spec["choices"], [window])
        r = client.get(f"{API}/missions/{mission_id}/windows/{window['name']}/flow")
        assert r.status_code == 200, r.text
        out = r.json()
        assert out["window"] == window["name"] and out["t"] == 0 and out["steady"] is True
        check_arrows(out, core, 400)
        r = client.get(
            f"{API}/missions/{mission_id}/windows/{window['name']}/flow",
            params={"max_arrows": 37, "t": 1800.5},
        )
        assert r.status_code == 200, r.text
        few = r.json()
        assert few["t"] == 1800.5 and few["stride"] > out["stride"]
        check_arrows(few, core, 37)
    r = client.get(f"{API}/missions/{mission_id}/windows/ebb/flow", params={"max_arrows": 2000})
    assert r.status_code == 200 and 400 < len(r.json()["features"]) <= 2000


def test_flow_arrows_refuse_bad_parameters(solved_demo):
    client = solved_demo.as_("viewer")
    base = f"{API}/missions/{demo_mission_id(solved_demo)}/windows"
    cases = {
        "max_arrows=0": "max_arrows",
        "max_arrows=-5": "max_arrows",
        "max_arrows=2001": "limit of 2000",
        "max_arrows=100001": "max_arrows",
        "max_arrows=abc": "max_arrows",
        "max_arrows=1.5": "max_arrows",
        "t=-1": "t:",
        "t=nan": "t:",
        "t=inf": "t:",
        "t=1e9": "t:",
        "t=": "t:",
    }
    for query, word in cases.items():
        r = client.get(f"{base}/ebb/flow?{query}")
        assert r.status_code == 422, (query, r.text)
        assert word in r.json()["detail"], (query, r.text)
    for url in (f"{base}/nope/flow", f"{API}/missions/424242/windows/ebb/flow"):
        r = client.get(url)
        assert r.status_code == 404, r.text
        assert "nope" in r.json()["detail"] or "424242" in r.json()["detail"]
    r = client.get(f"{base}/{'x' * 5000}/flow")
    assert r.status_code == 404
    r = client.get(f"{base}/%00/flow")
    assert r.status_code == 404


def varying_csv() -> bytes:
    """A current over the channel (local x −60…60 m, y 0…1000 m) that varies across it:
    v = −0.3 − 0.004·|x| m/s and a small cross-stream u, at points every 20 m."""
    x, y = np.meshgrid(np.arange(-220.0, 221.0, 20.0), np.arange(-20.0, 1021.0, 20.0))
    u = 0.02 * np.sin(y.ravel() / 200.0)
    v = -0.3 - 0.004 * np.abs(x.ravel())
    lon, lat = _TO_LONLAT.transform(x.ravel() + ORIGIN[0], y.ravel() + ORIGIN[1])
    rows = [f"{a:.8f},{b:.8f},{c:.6f},{d:.6f}" for a, b, c, d in zip(lon, lat, u, v, strict=True)]
    return ("lon,lat,u,v\n" + "\n".join(rows) + "\n").encode()


def test_flow_arrows_of_an_uploaded_file_window(service):
    mission = create_channel_mission(service.as_("planner"))
    base = f"{API}/missions/{mission['id']}"
    data = varying_csv()
    r = service.as_("planner").post(f"{base}/flow-files", files={"file": ("river.csv", data)})
    assert r.status_code == 201, r.text
    flow_file = r.json()
    window = {
        "name": "from-file",
        "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0},
        "flow": {"kind": "file", "flow_file_id": flow_file["id"]},
    }
    assert service.as_("planner").post(f"{base}/windows", json=window).status_code == 201
    r = service.as_("viewer").get(f"{base}/windows/from-file/flow", params={"max_arrows": 150})
    assert r.status_code == 200, r.text
    spec = channel_spec()
    file_window = {
        **window,
        "flow": {"kind": "file", "format": "csv", "sha256": flow_file["sha256"], "time": None},
    }
    core = build_mission(
        spec["mission"], spec["choices"], [file_window], flow_files={flow_file["sha256"]: data}
    )
    check_arrows(r.json(), core, 150)
    speeds = [f["properties"]["speed"] for f in r.json()["features"]]
    assert max(speeds) - min(speeds) > 0.1  # the arrows show the variation across the channel
    # The synthetic window of the same mission is another field.
    r = service.as_("viewer").get(
        f"{base}/windows/{spec['windows'][0]['name']}/flow", params={"max_arrows": 150}
    )
    assert r.status_code == 200
    assert [f["properties"]["speed"] for f in r.json()["features"]] != speeds
    # Editing the window changes what is served (no stale cache).
    faster = {**window, "flow": {"kind": "file", "flow_file_id": flow_file["id"]}}
    csv2 = varying_csv().replace(b",-0.", b",-1.")
    r = service.as_("planner").post(f"{base}/flow-files", files={"file": ("faster.csv", csv2)})
    assert r.status_code == 201, r.text
    faster["flow"]["flow_file_id"] = r.json()["id"]
    assert service.as_("planner").put(f"{base}/windows/from-file", json=faster).status_code == 200
    r = service.as_("viewer").get(f"{base}/windows/from-file/flow", params={"max_arrows": 150})
    assert min(f["properties"]["speed"] for f in r.json()["features"]) > 1.0


# -- the hover readout ----------------------------------------------------------------------


def test_sample_equals_the_decoded_policy_cells(solved_demo):
    client = solved_demo.as_("viewer")
    rng = np.random.default_rng(7)
    for (window, choice), policy in sorted(demo_policies(solved_demo).items())[:3]:
        onboard = decoded(solved_demo, policy)
        g = onboard.meta.grid
        to_lonlat = Transformer.from_crs(g.epsg, 4326, always_xy=True)
        cells = list(zip(rng.integers(0, g.ny, 25), rng.integers(0, g.nx, 25), strict=True))
        cells += [(0, 0), (g.ny - 1, g.nx - 1), (g.ny // 2, g.nx // 2)]
        for j, i in cells:
            lon, lat = to_lonlat.transform(g.x0 + i * g.dx, g.y0 + j * g.dy)
            r = client.get(f"{API}/policies/{policy['id']}/sample", params={"lon": lon, "lat": lat})
            assert r.status_code == 200, r.text
            out = r.json()
            assert out["inside_grid"] is True and out["cell"] == [j, i], (window, choice)
            shore, center = onboard.cell_v_shore(j, i), onboard.cell_v_center(j, i)
            assert out["v_shore_s"] == (None if math.isinf(shore) else shore)
            assert out["v_center_s"] == (None if math.isinf(center) else center)
            heading = onboard.cell_heading(j, i)
            if heading is None:
                assert out["heading_deg"] is None
            else:
                assert out["heading_deg"] == pytest.approx(
                    grid_to_true_bearing(*heading, lon, lat, g.epsg), abs=1e-9
                )
            assert out["policy_id"] == policy["id"]


def test_sample_outside_the_grid_and_hostile_coordinates(solved_demo):
    client = solved_demo.as_("viewer")
    policy = next(iter(demo_policies(solved_demo).values()))
    url = f"{API}/policies/{policy['id']}/sample"
    for lon, lat in [(0, 0), (-121.0, 38.24), (180, 90), (-180, -90), (-121.52, 38.3)]:
        r = client.get(url, params={"lon": lon, "lat": lat})
        assert r.status_code == 200, r.text
        out = r.json()
        assert out["inside_grid"] is False and out["cell"] is None
        assert out["v_shore_s"] is None and out["v_center_s"] is None
    bad = [
        "lon=nan&lat=38", "lon=-121.5&lat=inf", "lon=-inf&lat=38", "lon=181&lat=38",
        "lon=-121.5&lat=-90.01", "lon=abc&lat=38", "lon=-121.5", "lat=38", "",
        "lon=1e400&lat=38", "lon=%00&lat=38", "lon=-121.5&lat=" + "9" * 5000,
    ]  # fmt: skip
    for query in bad:
        r = client.get(f"{url}?{query}")
        assert r.status_code == 422, (query, r.status_code, r.text[:200])
        assert "lon" in r.json()["detail"] or "lat" in r.json()["detail"], query
    r = client.get(f"{API}/policies/424242/sample", params={"lon": -121.52, "lat": 38.24})
    assert r.status_code == 404 and "424242" in r.json()["detail"]


# -- failing cells -------------------------------------------------------------------------


def test_feasibility_lists_the_failing_cells(solved_demo):
    client = solved_demo.as_("viewer")
    seen_failing = 0
    for policy in demo_policies(solved_demo).values():
        r = client.get(f"{API}/policies/{policy['id']}/feasibility")
        assert r.status_code == 200, r.text
        out = r.json()
        summary = policy["feasibility"]
        assert out["summary"] == summary and out["policy_id"] == policy["id"]
        features = out["cells"]["features"]
        assert len(features) == summary["failing_cells"] and out["truncated"] is False
        seen_failing += bool(features)
        assert summary["ok"] == (not features)
        places = summary["places"]  # the same cells, grouped and located by region
        listed = sum(p["cells"] for p in places)
        assert listed == summary["failing_cells"] or len(places) == MAX_PLACES
        assert all(p["region"] in {"R1", "R2", "R3", "R4", "R5", "R6"} for p in places)
        if not features:
            continue
        onboard = decoded(solved_demo, policy)
        g = onboard.meta.grid
        from_lonlat = Transformer.from_crs(4326, g.epsg, always_xy=True)
        for f in features:
            p = f["properties"]
            x, y = from_lonlat.transform(*f["geometry"]["coordinates"])
            assert round((x - g.x0) / g.dx) == p["col"] and round((y - g.y0) / g.dy) == p["row"]
            assert p["v_shore_s"] == onboard.cell_v_shore(p["row"], p["col"])
            assert p["v_shore_s"] <= onboard.meta.shore_s  # a cell of D
    # Every demo policy fails on a few entry cells beside L (docs/status.md, Known limits).
    assert seen_failing >= 4
    r = client.get(f"{API}/policies/424242/feasibility")
    assert r.status_code == 404


# -- simulations ---------------------------------------------------------------------------


def simulate(service, mission_id, role="planner", **body):
    body = {"window": "ebb", "launch": LAUNCH, "counts": {"main": 4, "side": 2}} | body
    return service.as_(role).post(f"{API}/missions/{mission_id}/simulations", json=body)


def test_a_fleet_simulated_from_the_map_reaches_its_branches(solved_demo):
    mission_id = demo_mission_id(solved_demo)
    r = simulate(solved_demo, mission_id, compare_passive=True, seed=5)
    assert r.status_code == 200, r.text
    out = r.json()
    assert (out["window"], out["seed"], out["duration_s"]) == ("ebb", 5, 7200.0)
    assert out["controlled"] is True and out["disturbance"] == "constant"
    drifters = out["drifters"]
    assert sorted(d["path_choice"] for d in drifters) == ["main"] * 4 + ["side"] * 2
    # A mission drawn in the planner has no branch polygons: a drifter's branch is the lane it
    # entered. Since issue 11's certified policies (smaller margin, smaller D) one main-branch
    # drifter of this seed leaves the reach without entering its lane (docs/status.md, Known
    # limits).
    for d in drifters:
        assert d["outcome"] in {"reached", "exited"}, d
        assert d["branch"] in {d["path_choice"], None}, d
    metrics = out["metrics"]
    assert metrics["drifters"] == 6 and metrics["reached_assigned"] >= 5
    assert metrics["beached"] == 0
    main = metrics["per_path"]["main"]
    assert main["drifters"] == 4 and main["reached_assigned"] >= 3 and main["beached"] == 0
    assert 0 < metrics["motors_off_fraction"] < 1
    passive = out["passive_metrics"]
    assert passive["drifters"] == 6 and passive["motors_off_fraction"] == 1.0
    assert passive["reached_assigned"] < 6  # without motors the fork beaches or misroutes them
    # Tracks: segments by mode, contiguous, in the water.
    features = out["trajectories"]["features"]
    modes = {f["properties"]["mode"] for f in features}
    assert modes == {"drift", "actuate"}
    for d in drifters:
        mine = [f for f in features if f["properties"]["drifter"] == d["drifter"]]
        assert len(mine) == d["segments"] >= 1
        assert all(f["properties"]["path_choice"] == d["path_choice"] for f in mine)
        for a, b in itertools.pairwise(mine):
            assert a["properties"]["mode"] != b["properties"]["mode"]
            assert a["geometry"]["coordinates"][-1] == b["geometry"]["coordinates"][0]
    # The policies are those the manifest serves for the window.
    served = {p["path_choice"]: p for p in out["policies"]}
    policies = demo_policies(solved_demo)
    for choice in ("main", "side"):
        assert served[choice]["policy_id"] == policies[("ebb", choice)]["id"]
        assert served[choice]["sha256"] == policies[("ebb", choice)]["sha256"]
        assert served[choice]["current"] is True
    # Passive only: no motor ever runs.
    r = simulate(solved_demo, mission_id, controlled=False, duration_s=900)
    assert r.status_code == 200, r.text
    assert {f["properties"]["mode"] for f in r.json()["trajectories"]["features"]} == {"drift"}
    assert r.json()["passive_metrics"] is None


def test_simulation_input_is_checked(solved_demo):
    mission_id = demo_mission_id(solved_demo)
    land = [-121.526, 38.2475]  # west of the upstream channel
    cases = [
        ({"launch": [LAUNCH[0], land]}, "launch point 2"),
        ({"launch": [land, LAUNCH[1]]}, "launch point 1"),
        ({"launch": [LAUNCH[0], [-121.5205, 38.2]]}, "launch point 2"),  # past the reach
        ({"counts": {"main": 60, "side": 41}}, "limit of 100"),
        ({"counts": {"main": 4, "nope": 1}}, "nope"),
        ({"counts": {"main": 0}}, "no drifter"),
        ({"counts": {}}, "counts"),
        ({"counts": {"main": -1}}, "counts.main"),
        ({"counts": {"main": "4"}}, "counts.main"),
        ({"counts": {"main": 2.5}}, "counts.main"),
        ({"counts": {"main": 10**9}}, "counts.main"),
        ({"counts": {"x" * 33: 1}}, "counts"),
        ({"window": "nope"}, "nope"),
        ({"window": ""}, "window"),
        ({"duration_s": 4 * 3600 + 1}, "limit of 14400"),
        ({"duration_s": 0}, "duration_s"),
        ({"duration_s": -5}, "duration_s"),
        ({"seed": -1}, "seed"),
        ({"seed": 2**40}, "seed"),
        ({"disturbance": "tornado"}, "disturbance"),
        ({"launch": [LAUNCH[0]]}, "launch"),
        ({"launch": [*LAUNCH, LAUNCH[0]]}, "launch"),
        ({"launch": [[-200, 38.0], LAUNCH[1]]}, "launch"),
        ({"launch": [[-121.52, 95.0], LAUNCH[1]]}, "launch"),
        ({"launch": [["a", "b"], LAUNCH[1]]}, "launch"),
        ({"launch": "somewhere"}, "launch"),
        ({"extra": 1}, "extra"),
        ({"controlled": "maybe"}, "controlled"),
        ({"controlled": "false"}, "controlled"),
        ({"compare_passive": 1}, "compare_passive"),
        ({"seed": "3"}, "seed"),
        ({"launch": [["-121.52", "38.247"], LAUNCH[1]]}, "launch"),
    ]
    for change, word in cases:
        r = simulate(solved_demo, mission_id, **change)
        assert r.status_code == 422, (change, r.status_code, r.text[:300])
        assert word in r.json()["detail"], (change, r.json()["detail"])
    # NaN and infinity written as JSON tokens (Python's parser accepts them).
    for token in ("NaN", "Infinity", "-Infinity"):
        body = json.dumps({"window": "ebb", "counts": {"main": 1}}).replace(
            "}}", f'}}, "launch": [[{token}, 38.24], [-121.52, 38.24]]}}'
        )
        r = solved_demo.as_("planner").post(
            f"{API}/missions/{mission_id}/simulations", content=body,
            headers={"content-type": "application/json"},
        )  # fmt: skip
        assert r.status_code == 422, (token, r.text)
        assert "launch" in r.json()["detail"]
    for body in (b"{", b"[]", b"null", b'"x"'):
        r = solved_demo.as_("planner").post(
            f"{API}/missions/{mission_id}/simulations", content=body,
            headers={"content-type": "application/json"},
        )  # fmt: skip
        assert r.status_code == 422, body
    r = simulate(solved_demo, 424242)
    assert r.status_code == 404 and "424242" in r.json()["detail"]
    # An oversized body is refused before it is read.
    r = solved_demo.as_("planner").post(
        f"{API}/missions/{mission_id}/simulations",
        content=b'{"window": "' + b"x" * (5 * 2**20) + b'"}',
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 413


def test_a_stressed_simulation_echoes_its_options_and_finds_its_margin(solved_demo):
    """The stress options of issue 12 reach the simulator: the answer says what ran, a
    margin is bisected only when asked, and it is a bracket: the same request at the margin's
    wind beaches nobody (the worst case is what the margin is about)."""
    mission_id = demo_mission_id(solved_demo)
    plain = simulate(solved_demo, mission_id, duration_s=600)
    assert plain.status_code == 200, plain.text
    out = plain.json()
    assert (out["wind_speed_m_s"], out["design_b_max_m_s"]) == (0.1, 0.1)
    assert (out["current_error"], out["gps_sigma_m"], out["control_period_s"]) == (0, 2, 2)
    assert out["actuator_response_s"] == 0
    assert out["robustness_margin_m_s"] is None and out["robustness"] is None
    stress = {
        "disturbance": "worst", "current_error": 0.2, "gps_sigma_m": 5,
        "control_period_s": 10, "actuator_response_s": 5, "seed": 3, "duration_s": 3600,
        "counts": {"main": 2, "side": 2},
    }  # fmt: skip
    r = simulate(solved_demo, mission_id, wind_speed_m_s=0.15, robustness_margin=True, **stress)
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["wind_speed_m_s"] == 0.15 and out["design_b_max_m_s"] == 0.1
    assert (out["current_error"], out["gps_sigma_m"], out["control_period_s"]) == (0.2, 5, 10)
    assert out["actuator_response_s"] == 5 and out["disturbance"] == "worst"
    assert out["metrics"]["drifters"] == 4
    margin, robustness = out["robustness_margin_m_s"], out["robustness"]
    assert robustness["margin_m_s"] == margin and robustness["tolerance_m_s"] == 0.005
    assert robustness["rollouts"] == len(robustness["probes"]) >= 2
    if not robustness["capped"]:
        assert 0 < robustness["beached_above_m_s"] - margin <= 0.005
    at = simulate(solved_demo, mission_id, wind_speed_m_s=margin, **stress)
    assert at.status_code == 200, at.text
    assert at.json()["metrics"]["beached"] == 0


def test_stress_options_refuse_hostile_values(solved_demo):
    mission_id = demo_mission_id(solved_demo)
    fields = ("wind_speed_m_s", "current_error", "gps_sigma_m", "control_period_s",
              "actuator_response_s")  # fmt: skip
    hostile = [-1, -1e-9, 1e308, 10**400 // 10**300, "0.1", "NaN", "nan", "Infinity", "",
               [0.1], {"m": 0.1}, True]  # fmt: skip
    for name in fields:
        for value in hostile:
            r = simulate(solved_demo, mission_id, duration_s=60, **{name: value})
            assert r.status_code == 422, (name, value, r.status_code, r.text[:300])
            assert name in r.json()["detail"], (name, value, r.json()["detail"])
        # NaN and infinity as JSON tokens (Python's parser accepts them).
        for token in ("NaN", "Infinity", "-Infinity"):
            body = json.dumps({"window": "ebb", "launch": LAUNCH, "counts": {"main": 1}})
            body = body[:-1] + f', "{name}": {token}}}'
            r = solved_demo.as_("planner").post(
                f"{API}/missions/{mission_id}/simulations", content=body,
                headers={"content-type": "application/json"},
            )  # fmt: skip
            assert r.status_code == 422, (name, token, r.text[:300])
            assert name in r.json()["detail"]
    for change, word in [
        ({"wind_speed_m_s": 5.01}, "wind_speed_m_s"),
        ({"current_error": 1.01}, "current_error"),
        ({"gps_sigma_m": 1001}, "gps_sigma_m"),
        ({"control_period_s": 0.4}, "control_period_s"),
        ({"control_period_s": 601}, "control_period_s"),
        ({"control_period_s": 120, "duration_s": 60}, "control_period_s"),
        ({"actuator_response_s": 3601}, "actuator_response_s"),
        ({"robustness_margin": "yes"}, "robustness_margin"),
        ({"robustness_margin": 1}, "robustness_margin"),
    ]:
        r = simulate(solved_demo, mission_id, **({"duration_s": 60} | change))
        assert r.status_code == 422, (change, r.status_code, r.text[:300])
        assert word in r.json()["detail"], (change, r.json()["detail"])
    # Whole numbers are numbers; the edges of each range are allowed.
    r = simulate(
        solved_demo, mission_id, duration_s=60, wind_speed_m_s=0, current_error=1,
        gps_sigma_m=0, control_period_s=0.5, actuator_response_s=0,
    )  # fmt: skip
    assert r.status_code == 200, r.text
    assert r.json()["control_period_s"] == 0.5


def test_viewers_may_not_simulate(solved_demo):
    r = simulate(solved_demo, demo_mission_id(solved_demo), role="viewer")
    assert r.status_code == 403 and "needs the planner role" in r.json()["detail"]
    r = simulate(solved_demo, demo_mission_id(solved_demo), role="admin", duration_s=60)
    assert r.status_code == 200, r.text


def test_simulation_without_policies_is_a_conflict_naming_them(service):
    planner = service.as_("planner")
    mission = create_channel_mission(planner)
    spec = channel_spec()
    window = spec["windows"][0]["name"]
    # A launch line across the channel (local y = 900 m, x = ±30 m).
    lon, lat = _TO_LONLAT.transform([ORIGIN[0] - 30, ORIGIN[0] + 30], [ORIGIN[1] + 900] * 2)
    body = {"window": window, "launch": [[lon[0], lat[0]], [lon[1], lat[1]]], "counts": {"only": 3}}
    r = planner.post(f"{API}/missions/{mission['id']}/simulations", json=body)
    assert r.status_code == 409, r.text
    assert f"({window}, only)" in r.json()["detail"] and "solve" in r.json()["detail"]


def test_simulations_run_off_the_event_loop_and_are_bounded(solved_demo, monkeypatch):
    mission_id = demo_mission_id(solved_demo)
    client = solved_demo.client
    headers = solved_demo.auth("planner")
    body = {"window": "ebb", "launch": LAUNCH, "counts": {"main": 20, "side": 10}}
    done = {}

    def run():
        r = client.post(f"{API}/missions/{mission_id}/simulations", json=body, headers=headers)
        done["status"] = r.status_code

    worker = threading.Thread(target=run)
    worker.start()
    time.sleep(0.5)
    answered = []
    while worker.is_alive() and len(answered) < 5:
        start = time.monotonic()
        r = client.get(f"{API}/health")
        answered.append((r.status_code, time.monotonic() - start, worker.is_alive()))
    worker.join(120)
    assert done["status"] == 200
    assert answered and all(code == 200 for code, _, _ in answered)
    assert any(alive for _, _, alive in answered), "the simulation ended before a health check"
    assert min(t for _, t, _ in answered) < 1.0, answered
    # Beyond two at once a request waits, then is refused with 429.
    monkeypatch.setattr(planner_service, "SIMULATION_WAIT_S", 0.2)
    assert planner_service._SIMULATIONS.acquire(timeout=1)
    assert planner_service._SIMULATIONS.acquire(timeout=1)
    try:
        r = simulate(solved_demo, mission_id, duration_s=60)
        assert r.status_code == 429, r.text
        assert r.headers["Retry-After"] == "10" and "try again" in r.json()["detail"]
    finally:
        planner_service._SIMULATIONS.release()
        planner_service._SIMULATIONS.release()
    assert simulate(solved_demo, mission_id, duration_s=60).status_code == 200


def test_a_nul_in_a_window_or_path_choice_name_is_unknown_not_an_error(service):
    """PostgreSQL text cannot hold NUL: looking such a name up was a 500 there."""
    planner = service.as_("planner")
    mission = create_channel_mission(planner)
    base = f"{API}/missions/{mission['id']}"
    window = channel_spec()["windows"][0]
    for method, url, body in [
        ("GET", f"{base}/windows/a%00b/flow", None),
        ("DELETE", f"{base}/windows/%00", None),
        ("PUT", f"{base}/windows/%00", {**window, "name": "x"}),
        ("DELETE", f"{base}/path-choices/%00", None),
        ("PUT", f"{base}/path-choices/%00", {"name": "x", "shore": ["R1"], "center": ["C"]}),
    ]:
        r = service.as_("planner").request(method, url, json=body)
        assert r.status_code == 404, (method, url, r.status_code, r.text[:200])
        assert "has no" in r.json()["detail"]


def test_a_simulation_in_an_uploaded_current(service):
    """A window whose current is an uploaded file simulates like a synthetic one (a single
    path choice has no branch lane of its own, so drifters end by leaving the reach)."""
    mission = create_channel_mission(service.as_("planner"))
    base = f"{API}/missions/{mission['id']}"
    r = service.as_("planner").post(
        f"{base}/flow-files", files={"file": ("river.csv", varying_csv())}
    )
    assert r.status_code == 201, r.text
    window = {
        "name": "from-file",
        "validity": {"kind": "time_of_day", "start": 0.0, "end": 0.0},
        "flow": {"kind": "file", "flow_file_id": r.json()["id"]},
    }
    assert service.as_("planner").post(f"{base}/windows", json=window).status_code == 201
    r = service.as_("planner").post(f"{base}/solves", json={"windows": ["from-file"]})
    assert r.status_code == 202, r.text
    (job,) = wait_for_jobs(service.as_("viewer"), [j["id"] for j in r.json()["jobs"]])
    assert job["status"] == "successful", job["error"]
    lon, lat = _TO_LONLAT.transform([ORIGIN[0] - 30, ORIGIN[0] + 30], [ORIGIN[1] + 900] * 2)
    body = {
        "window": "from-file",
        "launch": [[lon[0], lat[0]], [lon[1], lat[1]]],
        "counts": {"only": 3},
        "duration_s": 3600,
    }
    r = service.as_("planner").post(f"{base}/simulations", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert [p["policy_id"] for p in out["policies"]] == [job["policy_id"]]
    assert out["metrics"]["beached"] == 0
    assert {d["outcome"] for d in out["drifters"]} == {"exited"}
    # Down the channel at 0.3-0.54 m/s: 900 m takes 30-50 minutes.
    assert all(1000 < d["exit_time_s"] < 3600 for d in out["drifters"])


def test_a_simulation_through_the_tide_switches_policy_at_the_window_end(solved_demo):
    """``through_tide``: every window's policies are served, the run starts 600 s before the
    ebb window's tidal-phase range ends (45°) and each drifter switches to `falling` then."""
    mission_id = demo_mission_id(solved_demo)
    r = simulate(solved_demo, mission_id, through_tide=True, duration_s=900, seed=1)
    assert r.status_code == 200, r.text
    out = r.json()
    tide = out["through_tide"]
    assert tide["start_window"] == "ebb" and tide["windows"] == ["ebb", "falling", "low", "rising"]
    assert tide["tidal_epoch"] == "2026-12-01T00:00:00Z"
    assert tide["start_phase_deg"] == pytest.approx(45.0 - 600.0 / 44712.0 * 360.0)
    assert tide["switches"] == 6 and tide["switch_times_s"] == [600.0]
    assert tide["switched"] == [["ebb", "falling"]]
    assert out["metrics"]["policy_switches"]["count"] == 6
    policies = demo_policies(solved_demo)
    served = {(p["window"], p["path_choice"]): p["policy_id"] for p in out["policies"]}
    assert served == {key: policies[key]["id"] for key in policies}
    assert len(served) == 8
    # Off by default, and a strict boolean.
    r = simulate(solved_demo, mission_id, duration_s=60)
    assert r.status_code == 200 and r.json()["through_tide"] is None
    assert "window" not in r.json()["policies"][0] or r.json()["policies"][0]["window"] is None
    r = simulate(solved_demo, mission_id, through_tide="yes", duration_s=60)
    assert r.status_code == 422 and "through_tide" in str(r.json()["detail"])
