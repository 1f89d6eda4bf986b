"""Fleet simulator: kinematics, seeding, the passive baseline and the guarantee check."""

import datetime as dt

import numpy as np
import pytest

from app.core.errors import InvalidInput
from app.core.mission import Mission
from app.core.policy import build_policy
from app.core.simulate import FleetConfig, simulate_fleet
from tests.support.missions import ORIGIN, channel_scenario
from tests.support.policies import files

NOW = dt.datetime(2026, 12, 12, tzinfo=dt.UTC)


def run(mission, *, launch=None, controlled=True, **options):
    config = FleetConfig(
        assignments={"only": options.pop("drifters", 6)},
        launch=launch or mission.launch,
        a_max=mission.a_max,
        b_max=options.pop("b_max", mission.b_max),
        **options,
    )
    window = mission.windows[0]
    return simulate_fleet(
        mission.grid, window.u, window.v, files(mission), mission.hazard(),
        mission.branch_masks(), config, beyond=mission.beyond_reach(), controlled=controlled,
    )  # fmt: skip


def test_passive_drifters_ride_the_current_exactly(channel):
    result = run(channel, controlled=False, b_max=0.0, max_time=1000.0)
    start = result.positions[0]
    # 0.6 m/s due south, no wind: after 800 s every drifter is 480 m further south.
    k = int(800 / 2.0)
    np.testing.assert_allclose(result.positions[k, :, 0], start[:, 0], atol=0.5)
    np.testing.assert_allclose(result.positions[k, :, 1], start[:, 1] - 480.0, atol=5.0)
    assert not result.beached.any()
    # Launched 950 m from the outflow end: out after about 950 / 0.6 = 1583 s... beyond 1000 s.
    assert np.isinf(result.exit_time).all()
    assert (result.motors_off_fraction == 1.0).all()


def test_passive_drifters_exit_through_the_outflow_and_reach_the_branch(channel):
    result = run(channel, controlled=False, b_max=0.0, max_time=2400.0)
    np.testing.assert_allclose(result.exit_time, 950.0 / 0.6, rtol=0.02)
    assert result.branch == ["only"] * 6
    assert result.metrics()["reached_assigned"] == 6


def test_same_seed_same_fleet_and_the_baseline_shares_the_launch(channel):
    a = run(channel, seed=3, max_time=600.0)
    b = run(channel, seed=3, max_time=600.0)
    passive = run(channel, seed=3, max_time=600.0, controlled=False)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.positions[0], passive.positions[0])
    other = run(channel, seed=4, max_time=600.0)
    assert not np.array_equal(a.positions[0], other.positions[0])


@pytest.mark.parametrize("disturbance", ["constant", "gusty", "worst"])
def test_disturbance_never_exceeds_its_bound(channel, disturbance):
    # With the current removed, a passive drifter moves only with the wind.
    result = run(channel, controlled=False, disturbance=disturbance, max_time=200.0)
    steps = np.diff(result.positions, axis=0) / 2.0

    speed = np.hypot(steps[..., 0], steps[..., 1] + 0.6)  # minus the uniform current
    assert np.nanmax(speed) <= channel.b_max * 1.05 + 0.01


def test_worst_case_wind_beaches_the_passive_fleet_but_not_the_controlled_one(channel):
    passive = run(channel, controlled=False, disturbance="worst", max_time=2400.0)
    controlled = run(channel, disturbance="worst", max_time=2400.0)
    assert passive.beached.sum() >= 4
    assert not controlled.beached.any()
    assert controlled.metrics()["reached_assigned"] == 6
    assert 0.0 < controlled.motors_off_fraction.mean() < 1.0


@pytest.mark.parametrize(("a_max", "feasible"), [(0.45, True), (0.13, False)])
def test_feasibility_report_predicts_who_fails_to_cross(a_max, feasible):
    # West-half launch, barrier across the west half downstream: the drifters must cross.
    mission = Mission.from_scenario(channel_scenario(a_max=a_max, b_max=0.1, barrier=True))
    policy = build_policy(mission, mission.windows[0], mission.path_choices["only"], created=NOW)
    X, Y = mission.grid.meshgrid()
    west_upstream = (Y - ORIGIN[1] > 480) & (X - ORIGIN[0] < -5)
    flagged = int((policy.feasibility.failing & west_upstream).sum())
    # Ample propulsion: no entry cell on the way to the crossing fails; weak: a whole edge does.
    assert (flagged == 0) if feasible else (flagged > 20)
    launch = ((ORIGIN[0] - 40.0, ORIGIN[1] + 900.0), (ORIGIN[0] - 15.0, ORIGIN[1] + 900.0))
    result = run(mission, launch=launch, disturbance="worst", gps_sigma=0.0, max_time=2400.0)
    # Where the report flags the entry cells, the simulator confirms: they hit T_shore.
    if feasible:
        assert not result.entered_shore.any()
    else:
        assert result.entered_shore.mean() >= 0.5


def test_bad_configuration_is_refused(channel):
    with pytest.raises(InvalidInput, match="disturbance"):
        FleetConfig({"only": 2}, ((0, 0), (1, 1)), 0.4, 0.1, disturbance="storm")
    with pytest.raises(InvalidInput, match="no drifter"):
        FleetConfig({"only": 0}, ((0, 0), (1, 1)), 0.4, 0.1)
    config = FleetConfig({"elsewhere": 2}, channel.launch, 0.4, 0.1)
    with pytest.raises(InvalidInput, match="no policy file"):
        window = channel.windows[0]
        simulate_fleet(channel.grid, window.u, window.v, {}, channel.hazard(), {}, config)


def test_origin_matches_the_channel():
    assert ORIGIN[0] > 600000
