"""Policy assembly (paper III.B) on a straight channel where the answers are known."""

import dataclasses
import datetime as dt
import json

import numpy as np
import pytest

from app.core.errors import InvalidInput
from app.core.mission import Mission
from app.core.policy import build_policy
from app.core.policyfile import decode
from tests.support.missions import channel_scenario, local_xy

NOW = dt.datetime(2026, 12, 12, tzinfo=dt.UTC)


@pytest.fixture(scope="module")
def policy(channel):
    return build_policy(channel, channel.windows[0], channel.path_choices["only"], created=NOW)


def test_the_synthetic_current_is_uniform_down_the_channel(channel):
    w = channel.windows[0]
    x, y = local_xy(channel)
    inside = (np.abs(x) < 50) & (y > 50) & (y < 950)
    np.testing.assert_allclose(w.v[inside], -0.6, rtol=0.02)
    assert np.abs(w.u[inside]).max() < 0.01


def test_v_shore_is_a_lower_bound_of_the_exact_push_time(channel, policy):
    # Exact: the push (0.1 m/s) goes straight at the nearer bank band edge (|x| = 54 m); the
    # current (0.6 m/s, along the banks) only carries the drifter downstream meanwhile.
    x, y = local_xy(channel)
    exact = (54.0 - np.abs(x)) / channel.a_push
    lands_inside = (y - 0.6 * exact > 20.0) & (np.abs(x) < 52.0) & (y < 980.0)
    V = policy.data.V_shore
    assert np.all(V[lands_inside] <= exact[lands_inside] + 1e-6), "V_shore over-estimates"
    # ... and not by much: at most 3 % plus two cells of push time below.
    assert np.all(V[lands_inside] >= 0.97 * exact[lands_inside] - 2 * 4.0 / 0.1)


def test_model_error_is_folded_into_both_games(channel, policy):
    """With a model error δ the true current may differ from the modelled one by any
    ``|e| ≤ δ``. Across the channel the worst ``e`` is uniform: toward the nearer bank it beaches
    the drifter in exactly ``d/(ā_push + δ)``, and against the drifter's crossing it leaves
    ``ā − b̄ − δ`` to reach the centre strip (|x| ≤ 10 m): both exact while the current, along
    the banks, only carries the drifter downstream meanwhile."""
    delta = 0.05
    # shore_s 200 s keeps the centre strip clear of the danger threshold (see the next test).
    robust = dataclasses.replace(channel, model_error=delta, shore_s=200.0)
    built = build_policy(robust, robust.windows[0], robust.path_choices["only"], created=NOW)
    x, y = local_xy(channel)
    shore_exact = (54.0 - np.abs(x)) / (channel.a_push + delta)
    beached_inside = (y - 0.6 * shore_exact > 20.0) & (np.abs(x) < 52.0) & (y < 980.0)
    V = built.data.V_shore[beached_inside]
    assert np.all(V <= shore_exact[beached_inside] + 1e-6), "V_shore over-estimates"
    # ... and not by much more than the margin: the exact value one cell (4 m) nearer the bank,
    # less 4 cells crossed at the local speed (10 %: near the outflow end the current is no
    # longer straight down the channel).
    w = robust.windows[0]
    local = (np.hypot(w.u, w.v) + channel.a_push + delta)[beached_inside]
    nearer = shore_exact[beached_inside] - 4.0 / (channel.a_push + delta)
    assert np.all(V >= 0.9 * nearer - 4 * 4.0 / local)
    # Without folding it in, that true current beaches the drifter sooner than the policy says.
    unfolded = policy.data.V_shore[beached_inside]
    assert np.count_nonzero(unfolded > shore_exact[beached_inside] + 1.0) > 1000

    center_exact = (np.abs(x) - 10.0) / (channel.a_max - channel.b_max - delta)
    crossing = (np.abs(x) > 14.0) & (np.abs(x) < 45.0) & (y - 0.6 * center_exact > 40.0)
    crossing &= y < 960.0
    np.testing.assert_allclose(
        built.data.V_center[crossing], center_exact[crossing], rtol=0.01, atol=1.0
    )
    assert built.certificate.push_m_s == pytest.approx(channel.a_push + delta)
    assert built.certificate.violations == 0


def test_the_target_region_keeps_clear_of_the_danger_threshold(channel):
    """The automaton switches the motors off in L, so no cell of L may be one the worst push
    beaches within ``shore_s``. With δ = 0.05 the push is 0.15 m/s, and the exact time from
    ``|x|`` to the bank band's edge (54 m) is 300 s at ``|x|`` = 9 m: the centre strip
    (``|x| ≤ 10`` m) is a target only inside that, less the margin."""
    robust = dataclasses.replace(channel, model_error=0.05)
    built = build_policy(robust, robust.windows[0], robust.path_choices["only"], created=NOW)
    x, y = local_xy(channel)
    exact = (54.0 - np.abs(x)) / (channel.a_push + 0.05)
    along = (y - 0.6 * exact > 20.0) & (y < 960.0)  # beached before the current carries it out
    L = built.target_region & along
    assert L.any(), "the strip's middle stays a target"
    assert np.all(exact[L] > robust.shore_s), "L holds a cell beached within shore_s"
    assert (built.targets.center_mask & along & ~L).any(), "the strip's edges were not cut"


def test_a_centre_target_wholly_in_danger_is_refused():
    """54 m at 0.1 m/s is 540 s. The current is slow (0.02 m/s), so that no part of the strip,
    which ends 20 m before the outflow, is carried out of the reach first (from there no push
    beaches the drifter at all, and that part would be clear)."""
    slow = Mission.from_scenario(channel_scenario(discharge=9.6))
    hurried = dataclasses.replace(slow, shore_s=600.0)
    with pytest.raises(InvalidInput, match="no part of the centre target is clear"):
        build_policy(hurried, hurried.windows[0], hurried.path_choices["only"], created=NOW)


def test_regions_follow_the_papers_definitions(policy):
    data, meta = policy.data, policy.data.meta
    L, D = policy.target_region, policy.danger_region
    assert np.array_equal(L, (data.V_center <= meta.center_s) & data.safe)
    assert np.array_equal(D, (data.V_shore <= meta.shore_s) & ~L)
    assert L.any() and D.any()
    assert not (L & D).any()


def test_heading_points_at_the_centre_strip_and_is_defined_in_the_safe_set(channel, policy):
    x, y = local_xy(channel)
    hx, hy = policy.data.hx, policy.data.hy
    safe_water = policy.data.safe & (np.abs(x) < 50) & (np.abs(x) > 14) & (y > 100) & (y < 900)
    assert np.isfinite(hx[safe_water]).all()
    # Steering across the current toward x = 0: the east component has the opposite sign of x.
    assert np.all(np.sign(hx[safe_water]) == -np.sign(x[safe_water]))
    np.testing.assert_allclose(np.hypot(hx, hy)[safe_water], 1.0, atol=1e-9)


def test_ample_propulsion_is_feasible_away_from_the_outflow(channel, policy):
    _x, y = local_xy(channel)
    failing = policy.feasibility.failing
    # Cells near the outflow edge are drifted out of the reach before they reach the strip.
    assert not failing[y > 150].any()


def test_weak_propulsion_is_reported_infeasible():
    weak = Mission.from_scenario(channel_scenario(a_max=0.13, b_max=0.1))
    policy = build_policy(weak, weak.windows[0], weak.path_choices["only"], created=NOW)
    report = policy.feasibility.summary()
    assert not report["ok"]
    _x, y = local_xy(weak)
    upstream = policy.feasibility.failing & (y > 300)
    assert upstream.sum() > 100  # the entry edge of the danger region, all along the channel
    assert report["worst_deficit_s"] > 0


def test_file_round_trip_and_contours(policy):
    data = decode(policy.encode())
    assert data.meta.path_choice == "only" and data.meta.window == "all-day"
    contours = policy.contours()
    roles = [f["properties"]["role"] for f in contours["features"]]
    assert roles == ["danger", "target", "infeasible"]  # no water is cut off in the channel
    lines = contours["features"][0]["geometry"]["coordinates"]
    assert lines, "the danger line V_shore = 300 s is drawn"
    lon, lat = np.array(lines[0]).T
    assert np.all(np.abs(lon + 121.52) < 0.01) and np.all(np.abs(lat - 38.245) < 0.01)
    json.dumps(contours)  # plain JSON, ready for the map


def test_only_the_outflow_end_joins_the_centre_target(channel):
    targets = channel.targets(channel.path_choices["only"], channel.windows[0])
    x, y = local_xy(channel)
    joined = (targets.center_sdf <= 0) & channel.beyond_reach()
    assert joined.any()
    assert (y[joined] < 0).all(), "the inflow end must not become a target"
    assert (np.abs(x[joined]) < 60).all(), "only where the water flows out"
    without_current = channel.targets(channel.path_choices["only"])
    assert not ((without_current.center_sdf <= 0) & channel.beyond_reach()).any()
