"""Simulation through the tide (issue 12 item 1, ``--through-tide``): the current follows the
tidal discharge continuously, and each drifter's on-board selection switches policy when a
validity range ends."""

import dataclasses
import datetime as dt
import hashlib
import json
import math

import numpy as np
import pytest

from app.core.errors import InvalidInput
from app.core.flow.tide import T_M2, TidalDischarge, parse_epoch, tidal_phase
from app.core.mission import Mission
from app.core.planner import simulate_mission, through_tide_start, tide_current
from app.core.policy import build_policy
from app.core.simulate import TideCurrent, robustness_margin, simulate_fleet
from tests.support.missions import channel_fleet, channel_scenario
from tests.support.policies import files

NOW = dt.datetime(2026, 12, 12, tzinfo=dt.UTC)
EPOCH = "2026-12-01T00:00:00Z"


@pytest.fixture(scope="module")
def tidal():
    """The straight test channel with a tide (288 ± 96 m³/s: 0.6 ± 0.2 m/s due south) and two
    tidal-phase windows: ``high`` 270°–90° solved at 0° (0.8 m/s), ``low`` 90°–270° at 180°
    (0.4 m/s)."""
    base = channel_scenario()
    scenario = dataclasses.replace(
        base,
        flow={**base.flow, "tidal_amplitude": 96.0},
        tidal_windows=[
            {"name": "high", "validity": {"kind": "tidal_phase", "start": 270.0, "end": 90.0},
             "phase": 0.0},
            {"name": "low", "validity": {"kind": "tidal_phase", "start": 90.0, "end": 270.0},
             "phase": 180.0},
        ],
        tidal_epoch=EPOCH,
    )  # fmt: skip
    mission = Mission.from_scenario(scenario)
    policies = {
        name: [build_policy(mission, w, choice, created=NOW).encode() for w in mission.windows]
        for name, choice in mission.path_choices.items()
    }
    return mission, policies


def test_the_current_at_time_t_is_the_unit_flow_times_the_discharge(tidal):
    mission, _ = tidal
    high, low = mission.windows
    start = through_tide_start(mission, high, lead_s=60.0)
    tide = tide_current(mission, start)
    epoch = parse_epoch(EPOCH)
    assert tide.tidal_epoch == epoch and tide.start == start
    assert tidal_phase(start + 60.0, epoch) == pytest.approx(90.0)  # where `high` ends
    for t in (0.0, 60.0, 1234.5, T_M2 / 3):
        q = 288.0 + 96.0 * math.cos(2 * math.pi * (start + t - epoch) / T_M2)
        assert tide.discharge_at(t) == pytest.approx(q, rel=1e-12)
        u, v = tide.field(t)
        np.testing.assert_array_equal(u, high.tide.unit_u * tide.discharge_at(t))
        np.testing.assert_array_equal(v, high.tide.unit_v * tide.discharge_at(t))
    # At a window's centre phase the current is that window's steady current.
    at_zero = tide_current(mission, epoch)
    np.testing.assert_array_equal(at_zero.field(0.0)[1], high.v)
    np.testing.assert_allclose(at_zero.field(T_M2 / 2)[1], low.v, rtol=1e-12, atol=1e-15)
    assert np.abs(high.v).max() == pytest.approx(0.8, rel=0.02)
    assert np.abs(low.v).max() == pytest.approx(0.4, rel=0.02)


def test_passive_drifters_ride_the_tidal_current_through_time(tidal):
    """No wind, no motors: in the uniform channel current ``v = −Q(t)/(h·W)`` a drifter moves
    south by ``∫Q dt / (h·W)`` (the exact integral of the cosine)."""
    mission, policies = tidal
    start = mission.tidal_epoch - 400.0  # 800 s about peak ebb: near 0.8 m/s
    tide = tide_current(mission, start)
    run = channel_fleet(mission, b_max=0.0, max_time=1000.0, through_tide=True)
    result = simulate_mission(
        mission, mission.windows[0], policies, run, controlled=False, tide=tide
    )
    k = 400  # 800 s
    speed = 0.6 / 288.0  # m/s per m³/s of the uniform channel
    travelled = (
        speed
        * TidalDischarge(288.0, 96.0, t0=tide.tidal_epoch).window_mean(start, start + 800.0)
        * 800.0
    )
    np.testing.assert_allclose(
        result.positions[0, :, 1] - result.positions[k, :, 1], travelled, rtol=2e-3
    )
    steady = 0.6 * 800.0  # what the mean current alone would carry them
    assert abs(travelled - steady) > 30.0  # the tide matters here


def test_the_through_tide_run_switches_policy_at_the_validity_boundary(tidal):
    mission, policies = tidal
    high = mission.windows[0]
    start = through_tide_start(mission, high, lead_s=60.0)
    run = channel_fleet(mission, max_time=600.0, through_tide=True)
    result = simulate_mission(mission, high, policies, run, tide=tide_current(mission, start))
    # Phase 90° is 60 s in: at the first fix from then on (2 s fixes: t = 60 s) every drifter
    # still in the reach switches from `high` to `low`, and never again in these 10 minutes.
    assert tidal_phase(start + 58.0, mission.tidal_epoch) < 90.0
    assert result.switches == [(60.0, d, "high", "low") for d in range(6)]
    metrics = result.metrics()
    assert metrics["policy_switches"] == {
        "count": 6,
        "drifters": 6,
        "times_s": [60.0],
        "windows": [("high", "low")],
    }
    assert metrics["reached_assigned"] >= 0 and metrics["beached"] == 0
    # Without through_tide the same window's steady run has no switches and no such key.
    steady = simulate_mission(mission, high, {"only": policies["only"][0]}, channel_fleet(mission))
    assert steady.switches is None and "policy_switches" not in steady.metrics()


def test_through_tide_composes_with_the_current_error_and_the_margin(tidal):
    mission, policies = tidal
    high = mission.windows[0]
    tide = tide_current(mission, through_tide_start(mission, high, lead_s=60.0))
    exact = simulate_mission(
        mission,
        high,
        policies,
        channel_fleet(mission, max_time=300.0, through_tide=True),
        tide=tide,
    )
    off = simulate_mission(
        mission, high, policies,
        channel_fleet(mission, max_time=300.0, through_tide=True, current_error=0.3), tide=tide,
    )  # fmt: skip
    np.testing.assert_array_equal(exact.positions[0], off.positions[0])  # same launch
    assert not np.array_equal(exact.positions[-1], off.positions[-1])
    assert off.switches and off.switches[0][2:] == ("high", "low")
    margin = robustness_margin(
        mission.grid, high.u, high.v, policies, mission.hazard(), mission.branch_masks(),
        channel_fleet(mission, max_time=300.0, through_tide=True), beyond=mission.beyond_reach(),
        tide=tide, tolerance=0.05,
    )  # fmt: skip
    assert margin.probes and 0.0 <= margin.margin_m_s <= margin.upper_m_s


def test_through_tide_needs_the_tidal_current_and_a_synthetic_flow(tidal):
    mission, policies = tidal
    high = mission.windows[0]
    with pytest.raises(InvalidInput, match="through_tide needs the tidal current"):
        simulate_mission(mission, high, policies, channel_fleet(mission, through_tide=True))
    tide = tide_current(mission, 0.0)
    with pytest.raises(InvalidInput, match="through_tide is off"):
        simulate_mission(
            mission, high, {"only": policies["only"][0]}, channel_fleet(mission), tide=tide
        )
    filed = dataclasses.replace(
        mission, windows=[high, dataclasses.replace(mission.windows[1], tide=None)]
    )
    with pytest.raises(InvalidInput, match="window 'low' takes its current from a flow file"):
        tide_current(filed, 0.0)
    whole = dataclasses.replace(high, validity=dataclasses.replace(high.validity, end=270.0))
    with pytest.raises(InvalidInput, match="whole tidal cycle"):
        through_tide_start(mission, whole)
    with pytest.raises(InvalidInput, match="through_tide must be true or false"):
        channel_fleet(mission, through_tide="yes")


def test_a_steady_run_is_bit_identical_to_the_simulator_before_the_tide():
    """A run without through_tide, with every stress option that touches the current or the
    dynamics, reproduces the rollout of the simulator before through-tide existed (commit
    bbc2d05, measured on this machine: the hash of its positions, motors, beachings, exit times
    and motors-off fractions). The hash depends on the policy files too: when their margin
    changed (session 15) it was measured again by running bbc2d05's simulator, from a worktree
    of that commit, on today's files (the earlier files gave the earlier hash there too)."""
    mission = Mission.from_scenario(channel_scenario())
    run = channel_fleet(
        mission, b_max=0.08, disturbance="gusty", seed=3, gps_sigma=3.0, max_time=600.0,
        current_error=0.2, actuator_response=5.0,
    )  # fmt: skip
    w = mission.windows[0]
    result = simulate_fleet(
        mission.grid, w.u, w.v, files(mission), mission.hazard(), mission.branch_masks(), run,
        beyond=mission.beyond_reach(),
    )  # fmt: skip
    h = hashlib.sha256()
    for a in (result.positions, result.actuating, result.beached, result.exit_time,
              result.motors_off_fraction):  # fmt: skip
        h.update(np.ascontiguousarray(a).tobytes())
    assert h.hexdigest() == "48cf912554a3eb32f41fe3292004a3c95b5d02c27a3f025f5c93bf2e7e6479e1"
    assert isinstance(TideCurrent, type)


def test_the_command_line_runs_through_the_tide(capsys):
    """``driftnav simulate --through-tide``: today's keys, and the switches at 600 s (the run
    starts THROUGH_TIDE_LEAD_S before the ebb window's range ends at 45°)."""
    from app.cli import main

    args = ["simulate", "--scenario", "demo", "--resolution", "16", "--drifters", "4",
            "--side-branch", "2", "--no-margin", "--json"]  # fmt: skip
    assert main([*args, "--through-tide"]) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("drifters", "reached_assigned", "beached", "motors_off_fraction", "passive",
                "robustness_margin_m_s"):  # fmt: skip
        assert key in result, key
    tide = result["through_tide"]
    assert tide["start_window"] == "ebb" and tide["windows"] == ["ebb", "falling", "low", "rising"]
    assert tide["start_phase_deg"] == pytest.approx(45.0 - 600.0 / T_M2 * 360.0)
    assert tide["switches"] >= 1 and tide["switch_times_s"] == [600.0]
    assert tide["switched"] == [["ebb", "falling"]]
    assert set(result["feasibility"]["main"]) == {"ebb", "falling", "low", "rising"}
