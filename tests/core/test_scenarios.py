"""The shipped scenarios are well formed; the demo is laid out as Fig. 4 of the paper."""

import numpy as np
import pytest
import shapely
from shapely.geometry import shape

from app.core.mission import Mission
from app.core.planner import check_launch
from app.core.scenarios import DEMO, SCENARIOS, get_scenario


def regions():
    return {f["properties"]["label"]: shape(f["geometry"]) for f in DEMO.regions["features"]}


def test_regions_are_valid_polygons_near_walnut_grove():
    for label, geom in regions().items():
        assert geom.is_valid, label
        lon, lat = geom.centroid.x, geom.centroid.y
        assert abs(lon - -121.52) < 0.01 and abs(lat - 38.24) < 0.01, label
    assert sorted(regions()) == ["R1", "R2", "R3", "R4", "R5", "R6"]


def test_path_choices_are_the_papers():
    assert DEMO.path_choices["main"] == {"shore": ["R1", "R4", "R5"], "center": ["R6", "R3"]}
    assert DEMO.path_choices["side"] == {"shore": ["R1", "R2", "R3"], "center": ["R6", "R5"]}


def test_targets_lie_in_water_and_avoid_their_own_obstacles():
    water = shape(DEMO.water["geometry"])
    r = regions()
    for choice in DEMO.path_choices.values():
        center = shapely.union_all([r[k] for k in choice["center"]])
        shore = shapely.union_all([r[k] for k in choice["shore"]])
        assert center.difference(water).area < 1e-6 * center.area
        assert center.intersection(shore).area < 0.02 * center.area


def test_main_branch_is_west_and_wider():
    main, side = (shape(DEMO.branches[k]["geometry"]) for k in ("main", "side"))
    assert main.centroid.x < side.centroid.x
    # Looking downstream the west bank is ψ = 0 and the east bank 1, so the tongue's fraction
    # is the main (west) branch's share of the discharge.
    tongue = [b["fraction"] for b in DEMO.flow["banks"] if 0 < b["fraction"] < 1]
    assert tongue == [0.7]
    assert DEMO.assignments == {"main": 20, "side": 10}


def test_speeds_allow_a_center_solve():
    assert DEMO.a_max > DEMO.b_max > 0 and DEMO.a_push > 0


def test_unknown_scenario_lists_known_ones():
    with pytest.raises(KeyError, match="demo"):
        get_scenario("nowhere")


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_shipped_scenario_builds_and_launches_in_open_water(name):
    scenario = SCENARIOS[name]
    mission = Mission.from_scenario(scenario, resolution=10.0)
    assert [w.name for w in mission.windows] == [w["name"] for w in scenario.tidal_windows]
    assert list(mission.path_choices) == list(scenario.path_choices) == list(scenario.branches)
    assert set(scenario.assignments) <= set(scenario.path_choices)
    assert sum(scenario.assignments.values()) == 30
    for window in mission.windows:
        assert np.isfinite(window.u).all() and np.hypot(window.u, window.v).max() > scenario.a_max
    check_launch(mission, scenario.launch["geometry"]["coordinates"])  # raises if not
    for branch in mission.branch_masks().values():
        assert branch.any() and not (branch & mission.hazard()).all()
