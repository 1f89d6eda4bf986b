"""The JSON mission spec: same mission as the scenario path, hashed inputs, file flows, errors."""

import copy

import numpy as np
import pytest

from app.core.errors import GridTooLarge, InvalidFlow, InvalidGeometry, InvalidInput
from app.core.mission import Mission
from app.core.spec import build_mission, inputs_hash, mission_grid, scenario_spec
from tests.support.missions import channel_scenario


@pytest.fixture(scope="module")
def spec():
    return scenario_spec(channel_scenario())


def _hash(spec, **changes):
    s = copy.deepcopy(spec)
    for key, value in changes.items():
        s["mission"][key] = value
    return inputs_hash(s["mission"], s["choices"][0], s["windows"][0], "fast")


def test_spec_builds_the_scenarios_mission(spec):
    via_spec = build_mission(**spec)
    via_scenario = Mission.from_scenario(channel_scenario())
    assert via_spec.grid == via_scenario.grid
    for a, b in zip(via_spec.windows, via_scenario.windows, strict=True):
        assert a.validity == b.validity
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.v, b.v)


def test_hash_is_stable_and_sees_every_input(spec):
    assert _hash(spec) == _hash(copy.deepcopy(spec))
    assert _hash(spec) != _hash(spec, a_max=spec["mission"]["a_max"] + 0.01)
    assert _hash(spec) != _hash(spec, resolution_m=spec["mission"]["resolution_m"] * 2)
    m, c, w = spec["mission"], spec["choices"][0], spec["windows"][0]
    assert inputs_hash(m, c, w, "fast") != inputs_hash(m, c, w, "levelset")
    other = copy.deepcopy(w)
    other["flow"]["phase"] += 0.1
    assert inputs_hash(m, c, w, "fast") != inputs_hash(m, c, other, "fast")


def test_hash_refuses_nan(spec):
    with pytest.raises(ValueError):
        _hash(spec, a_max=float("nan"))


def test_file_flow_reads_uploaded_csv(spec):
    *_, grid = mission_grid(spec["mission"])
    X, Y = grid.meshgrid()
    lon, lat = grid.to_lonlat(X.ravel(), Y.ravel())
    lines = ["lon,lat,u,v"] + [f"{a:.8f},{b:.8f},0.0,-0.4" for a, b in zip(lon, lat, strict=True)]
    data = "\n".join(lines).encode()
    window = copy.deepcopy(spec["windows"][0])
    window["flow"] = {"kind": "file", "format": "csv", "sha256": "ab" * 32}
    mission = build_mission(
        spec["mission"], spec["choices"], [window], flow_files={"ab" * 32: data}
    )
    v = mission.windows[0].v
    water = v != 0
    assert water.sum() > 100
    # UTM grid north is within a degree of true north here: v ≈ −0.4 cos(convergence).
    np.testing.assert_allclose(v[water], -0.4, rtol=2e-4)


def test_missing_flow_file_is_named(spec):
    window = copy.deepcopy(spec["windows"][0])
    window["flow"] = {"kind": "file", "format": "csv", "sha256": "cd" * 32}
    with pytest.raises(InvalidFlow, match="flow file cdcdcdcdcdcd"):
        build_mission(spec["mission"], spec["choices"], [window])


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("b_max", 0.5, "b_max .* must be below a_max"),
        ("a_push", 0.0, "a_push must be > 0"),
        ("shore_s", -1.0, "shore_s must be a positive number"),
        ("name", "x" * 65, "longer than 64 bytes"),
        ("name", "", "non-empty"),
    ],
)
def test_bad_parameters_are_named(spec, key, value, message):
    bad = copy.deepcopy(spec["mission"])
    bad[key] = value
    with pytest.raises(InvalidInput, match=message):
        mission_grid(bad)


def test_grid_limit_and_unknown_region(spec):
    with pytest.raises(GridTooLarge):
        mission_grid(spec["mission"], max_cells=1000)
    choice = {"name": "x", "shore": ["R1", "nope"], "center": ["C"]}
    with pytest.raises(InvalidGeometry, match="nope"):
        build_mission(spec["mission"], [choice], [])
