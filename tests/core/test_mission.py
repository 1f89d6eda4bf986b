"""Mission assembly from a scenario: bad inputs get clear errors, the reach is honoured."""

import dataclasses

import numpy as np
import pytest

from app.core.errors import GridTooLarge, InvalidFlow, InvalidGeometry
from app.core.mission import Mission
from tests.support.missions import channel_scenario


def test_bank_point_outside_the_reach_is_named():
    scenario = channel_scenario()
    flow = dict(scenario.flow)
    flow["banks"] = [dict(flow["banks"][0], position=[-121.0, 38.0]), flow["banks"][1]]
    with pytest.raises(InvalidFlow, match="outside the modelled reach"):
        Mission.from_scenario(dataclasses.replace(scenario, flow=flow))


def test_bank_point_in_the_water_is_refused():
    scenario = channel_scenario()
    water_point = scenario.launch["geometry"]["coordinates"][0]
    flow = dict(scenario.flow)
    flow["banks"] = [dict(flow["banks"][0], position=water_point), flow["banks"][1]]
    with pytest.raises(InvalidFlow):
        Mission.from_scenario(dataclasses.replace(scenario, flow=flow))


def test_cell_limit_suggests_a_coarser_resolution():
    with pytest.raises(GridTooLarge, match="resolution of about"):
        Mission.from_scenario(channel_scenario(), resolution=0.5, max_cells=100_000)


def test_self_intersecting_region_is_named():
    scenario = channel_scenario()
    bowtie = {
        "type": "Feature",
        "properties": {"label": "R9"},
        "geometry": {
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
        },
    }
    regions = {"type": "FeatureCollection", "features": [*scenario.regions["features"], bowtie]}
    with pytest.raises(InvalidGeometry, match="R9"):
        Mission.from_scenario(dataclasses.replace(scenario, regions=regions))


def test_unknown_window_lists_the_known_ones(channel):
    with pytest.raises(KeyError, match="all-day"):
        channel.window("dawn")


def test_cells_past_the_reach_are_neither_hazard_nor_shore(channel):
    beyond = channel.beyond_reach()
    assert beyond.any()  # the snapped grid edge adds a row or column here
    assert not (channel.hazard() & beyond).any()
    targets = channel.targets(channel.path_choices["only"])
    assert not (targets.shore_mask & beyond).any()
    window = channel.windows[0]
    assert np.all(window.u[beyond] == 0) and np.all(window.v[beyond] == 0)
