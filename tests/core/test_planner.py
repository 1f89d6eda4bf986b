"""The planner's map queries (app.core.planner) on the demo fork: flow arrows, the point
readout, failing cells and the fleet rollout as GeoJSON, checked against the fields and the
decoded policy files they come from."""

import datetime as dt
import itertools
import math

import numpy as np
import pytest

from app.core.errors import InvalidInput
from app.core.mission import Mission
from app.core.onboard import OnboardPolicy, grid_to_true_bearing
from app.core.planner import (
    check_launch,
    failing_cells,
    fleet_config,
    fleet_geojson,
    flow_arrows,
    grid_of,
    point_readout,
    simulate_mission,
    water_cells,
)
from app.core.policy import build_policy
from app.core.scenarios import DEMO

NOW = dt.datetime(2026, 12, 16, tzinfo=dt.UTC)


@pytest.fixture(scope="module")
def demo():
    return Mission.from_scenario(DEMO)


@pytest.fixture(scope="module")
def policies(demo):
    """window name → choice → built Policy, for ebb (failing cells in both) and low (main ok)."""
    return {
        w.name: {
            name: build_policy(demo, w, choice, created=NOW)
            for name, choice in demo.path_choices.items()
        }
        for w in demo.windows
        if w.name in ("ebb", "low")
    }


def _cells(grid, features):
    lon = np.array([f["geometry"]["coordinates"][0] for f in features])
    lat = np.array([f["geometry"]["coordinates"][1] for f in features])
    x, y = grid.from_lonlat(lon, lat)
    row, col = grid.fractional_index(x, y)
    return np.asarray(row), np.asarray(col)


@pytest.mark.parametrize("max_arrows", [1, 7, 100, 400, 2000, 10**6])
def test_flow_arrows_lie_on_water_cells_and_carry_the_field(demo, max_arrows):
    window = demo.windows[0]
    grid = demo.grid
    out = flow_arrows(demo, window, max_arrows=max_arrows)
    features = out["features"]
    water = water_cells(demo)
    assert 1 <= len(features) <= max_arrows
    row, col = _cells(grid, features)
    # Each point is a cell centre (to the 1e-7° rounding, ~1 cm) and that cell is water.
    assert np.abs(row - np.rint(row)).max() < 0.01 and np.abs(col - np.rint(col)).max() < 0.01
    row, col = np.rint(row).astype(int), np.rint(col).astype(int)
    assert water[row, col].all()
    # A regular subgrid: one stride along both axes.
    stride = out["stride"]
    assert out["spacing_m"] == stride * grid.dx
    assert len(set(row % stride)) == 1 and len(set(col % stride)) == 1
    # The smallest stride that fits: one finer would exceed the limit.
    if stride > 1:
        finer = water[(stride - 1) // 2 :: stride - 1, (stride - 1) // 2 :: stride - 1]
        assert finer.sum() > max_arrows
    else:
        assert len(features) == water.sum()
    # The values are the field's at those cells, rotated to true north with the length kept.
    speed = np.hypot(window.u[row, col], window.v[row, col])
    props = [f["properties"] for f in features]
    np.testing.assert_allclose([p["speed"] for p in props], speed, rtol=1e-12)
    np.testing.assert_allclose([math.hypot(p["u"], p["v"]) for p in props], speed, rtol=1e-9)
    for p, f, j, i in zip(props, features, row, col, strict=True):
        lon, lat = f["geometry"]["coordinates"]
        expected = grid_to_true_bearing(window.u[j, i], window.v[j, i], lon, lat, grid.epsg)
        assert abs((p["bearing_deg"] - expected + 180) % 360 - 180) < 1e-6
        own = math.degrees(math.atan2(p["u"], p["v"]))
        assert abs((own - p["bearing_deg"] + 180) % 360 - 180) < 1e-6


def test_flow_arrows_refuse_a_bad_count(demo):
    for bad in (0, -1, 2.5, True, "400", None):
        with pytest.raises(InvalidInput, match="max_arrows"):
            flow_arrows(demo, demo.windows[0], max_arrows=bad)


def test_point_readout_equals_the_decoded_cells(demo, policies):
    policy = OnboardPolicy.decode(policies["ebb"]["main"].encode())
    grid = demo.grid
    rng = np.random.default_rng(1)
    rows = rng.integers(0, grid.ny, 300)
    cols = rng.integers(0, grid.nx, 300)
    lon, lat = grid.to_lonlat(grid.xs[cols], grid.ys[rows])
    seen_heading = seen_inf = 0
    for j, i, a, b in zip(rows, cols, lon, lat, strict=True):
        out = point_readout(policy, float(a), float(b))
        assert out["inside_grid"] and out["cell"] == [int(j), int(i)]
        shore, center = policy.cell_v_shore(j, i), policy.cell_v_center(j, i)
        assert out["v_shore_s"] == (None if math.isinf(shore) else shore)
        assert out["v_center_s"] == (None if math.isinf(center) else center)
        seen_inf += math.isinf(center)
        heading = policy.cell_heading(j, i)
        if heading is None:
            assert out["heading_deg"] is None
        else:
            seen_heading += 1
            assert out["heading_deg"] == pytest.approx(
                grid_to_true_bearing(*heading, float(a), float(b), grid.epsg)
            )
        x, y = grid.xs[i], grid.ys[j]
        assert out["in_danger"] == policy.in_danger(x, y)
        assert out["in_target"] == policy.in_target(x, y)
    assert seen_heading > 50 and seen_inf > 10  # both kinds of cell were looked at


def test_point_readout_outside_the_grid_and_bad_coordinates(policies):
    policy = OnboardPolicy.decode(policies["ebb"]["main"].encode())
    for lon, lat in [(10.0, 50.0), (-121.0, 38.24), (180.0, 90.0), (-180.0, -90.0), (0.0, 0.0)]:
        out = point_readout(policy, lon, lat)
        assert out["inside_grid"] is False and out["cell"] is None
        assert out["v_shore_s"] is None and out["heading_deg"] is None
        assert out["in_danger"] is True and out["in_target"] is False  # as the controller sees it
    for lon, lat in [(math.nan, 38.0), (-121.5, math.inf), (181.0, 0.0), (0.0, -90.5), ("1", 2)]:
        with pytest.raises(InvalidInput, match=r"lon|lat"):
            point_readout(policy, lon, lat)


@pytest.mark.parametrize(("window", "choice"), [("ebb", "main"), ("ebb", "side"), ("low", "main")])
def test_failing_cells_are_the_feasibility_reports(demo, policies, window, choice):
    built = policies[window][choice]
    policy = OnboardPolicy.decode(built.encode())
    collection, cut = failing_cells(policy, built.contours())
    assert not cut
    expected = np.argwhere(built.feasibility.failing)
    assert len(collection["features"]) == built.feasibility.failing_cells == len(expected)
    got = sorted((f["properties"]["row"], f["properties"]["col"]) for f in collection["features"])
    assert got == sorted(map(tuple, expected.tolist()))
    if got:
        row, col = _cells(grid_of(policy), collection["features"])
        assert sorted(zip(np.rint(row).astype(int), np.rint(col).astype(int), strict=True)) == got
        for f in collection["features"]:
            p = f["properties"]
            assert p["v_shore_s"] == policy.cell_v_shore(p["row"], p["col"])
            if p["deficit_s"] is not None:
                assert p["deficit_s"] >= 0  # the cell fails: no time to reach L
    limited, cut = failing_cells(policy, built.contours(), limit=2)
    assert len(limited["features"]) == min(2, len(got)) and cut == (len(got) > 2)


def test_failing_cells_of_contours_without_an_outline(policies):
    policy = OnboardPolicy.decode(policies["ebb"]["main"].encode())
    assert failing_cells(policy, {"type": "FeatureCollection", "features": []}) == (
        {"type": "FeatureCollection", "features": []},
        False,
    )


def test_check_launch(demo):
    line = DEMO.launch["geometry"]["coordinates"]
    (xa, ya), (xb, yb) = check_launch(demo, line)
    assert math.hypot(xb - xa, yb - ya) == pytest.approx(120.0, abs=1.0)
    land = demo.grid.to_lonlat(demo.grid.xs[2], demo.grid.ys[2])
    land = [float(land[0]), float(land[1])]
    with pytest.raises(InvalidInput, match=r"launch point 2 .* not in open water"):
        check_launch(demo, [line[0], land])
    with pytest.raises(InvalidInput, match="launch point 1"):
        check_launch(demo, [land, line[1]])
    with pytest.raises(InvalidInput, match="launch point 1 must be a finite"):
        check_launch(demo, [[math.nan, 38.0], line[1]])
    # Both ends in water, one in each branch: the line crosses the tongue between them.
    grid = demo.grid
    lanes = demo.lane_masks()
    ends = []
    for name in ("main", "side"):
        j, i = np.argwhere(lanes[name])[len(np.argwhere(lanes[name])) // 2]
        lon, lat = grid.to_lonlat(grid.xs[i], grid.ys[j])
        ends.append([float(lon), float(lat)])
    with pytest.raises(InvalidInput, match="crosses land"):
        check_launch(demo, ends)


def test_a_fleet_rollout_as_geojson(demo, policies):
    window = demo.window("ebb")
    files = {name: p.encode() for name, p in policies["ebb"].items()}
    line = check_launch(demo, DEMO.launch["geometry"]["coordinates"])
    config = fleet_config(demo, line, {"main": 4, "side": 2, "unused": 0}, seed=3, duration_s=7200)
    assert dict(config.assignments) == {"main": 4, "side": 2}
    result = simulate_mission(demo, window, files, config)
    out = fleet_geojson(result, demo.grid)
    assert [d["path_choice"] for d in out["drifters"]] == result.paths
    assert sorted(result.paths) == ["main"] * 4 + ["side"] * 2
    features = out["trajectories"]["features"]
    for d in out["drifters"]:
        assert d["outcome"] == "reached" and d["branch"] == d["path_choice"]
        assert d["exit_time_s"] is not None
        mine = [f for f in features if f["properties"]["drifter"] == d["drifter"]]
        assert len(mine) == d["segments"] >= 1
        modes = [f["properties"]["mode"] for f in mine]
        assert set(modes) <= {"drift", "actuate"}
        assert all(a != b for a, b in itertools.pairwise(modes))  # alternate
        for a, b in itertools.pairwise(mine):  # contiguous
            assert a["geometry"]["coordinates"][-1] == b["geometry"]["coordinates"][0]
        assert all(len(f["geometry"]["coordinates"]) >= 2 for f in mine)
        first = mine[0]["geometry"]["coordinates"][0]
        x, y = demo.grid.from_lonlat(*first)
        # It starts on the launch line.
        (xa, ya), (xb, yb) = line
        cross = (xb - xa) * (float(y) - ya) - (yb - ya) * (float(x) - xa)
        assert abs(cross) / math.hypot(xb - xa, yb - ya) < 0.1
    # Motors did run on the way (the policy is doing something), and the tracks stay small.
    assert any(f["properties"]["mode"] == "actuate" for f in features)
    assert sum(len(f["geometry"]["coordinates"]) for f in features) < 20 * len(result.times)
    # The passive baseline: same launch, no motors, and it beaches drifters on this fork.
    passive = simulate_mission(demo, window, files, config, controlled=False)
    out = fleet_geojson(passive, demo.grid)
    assert {f["properties"]["mode"] for f in out["trajectories"]["features"]} == {"drift"}
    assert any(d["outcome"] == "beached" for d in out["drifters"])


def test_simulate_mission_uses_the_scenario_branches_like_the_cli(demo, policies):
    """The shipped scenario brings branch polygons; a planner mission uses its lanes."""
    window = demo.window("ebb")
    files = {name: p.encode() for name, p in policies["ebb"].items()}
    line = check_launch(demo, DEMO.launch["geometry"]["coordinates"])
    config = fleet_config(demo, line, {"main": 2, "side": 1}, seed=0, duration_s=600)
    result = simulate_mission(demo, window, files, config)
    assert result.times[-1] <= 600
    # Stopped before anyone reached a branch: every drifter timed out in the reach.
    out = fleet_geojson(result, demo.grid)
    assert {d["outcome"] for d in out["drifters"]} == {"timeout"}
