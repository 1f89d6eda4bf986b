"""Stress options of the fleet simulator (issue 12 item 1): the wind speed apart from the design
b̄, a current error (discharge off by F and a divergence-free perturbation that keeps out of the
banks), GPS noise, the control period, an actuator lag, and the robustness margin's bisection."""

import dataclasses
import datetime as dt
import itertools
import math

import numpy as np
import pytest
from scipy import ndimage

from app.core.errors import InvalidInput
from app.core.grid import Grid
from app.core.mission import Mission
from app.core.policy import build_policy
from app.core.scenarios import get_scenario
from app.core.simulate import (
    MARGIN_TOLERANCE,
    bisect_margin,
    channel_width,
    face_velocities,
    rk4_step,
    robustness_margin,
    simulate_fleet,
    stream_perturbation,
    true_current,
)
from tests.support.missions import channel_fleet

NOW = dt.datetime(2026, 12, 12, tzinfo=dt.UTC)


@pytest.fixture(scope="module")
def channel_files(channel):
    window = channel.windows[0]
    return {
        name: build_policy(channel, window, choice, created=NOW).encode()
        for name, choice in channel.path_choices.items()
    }


def run(mission, files, *, controlled=True, **options):
    window = mission.windows[0]
    return simulate_fleet(
        mission.grid, window.u, window.v, files, mission.hazard(), mission.branch_masks(),
        channel_fleet(mission, **options), beyond=mission.beyond_reach(), controlled=controlled,
    )  # fmt: skip


def water(mission):
    return ~mission.hazard() & ~mission.beyond_reach()


def perturbation(mission, seed=1):
    grid, hazard = mission.grid, mission.hazard()
    width = channel_width(grid, hazard, water(mission))
    psi = stream_perturbation(grid, hazard, np.random.default_rng(seed), width=width)
    return psi, width


# -- the perturbation ---------------------------------------------------------------------------


def test_face_velocities_follow_the_grid_axes():
    """u = ∂ψ/∂y, v = −∂ψ/∂x with rows going north and columns east, dx ≠ dy: checked on an
    analytic ψ against its exact derivatives (second order at the cell centres)."""
    grid = Grid(32610, 600000.0, 4200000.0, 3.0, 2.0, 120, 150)
    kx, ky = 2 * math.pi / 300.0, 2 * math.pi / 200.0
    xc = grid.x0 + (np.arange(grid.nx + 1) - 0.5) * grid.dx  # corner coordinates
    yc = grid.y0 + (np.arange(grid.ny + 1) - 0.5) * grid.dy
    XC, YC = np.meshgrid(xc, yc)
    psi = np.sin(kx * XC) * np.cos(ky * YC) + 0.01 * XC - 0.02 * YC
    _, (u, v) = face_velocities(psi, grid.dx, grid.dy)
    X, Y = grid.meshgrid()
    u_exact = -ky * np.sin(kx * X) * np.sin(ky * Y) - 0.02
    v_exact = -kx * np.cos(kx * X) * np.cos(ky * Y) - 0.01
    scale = max(kx, ky)
    assert np.abs(u - u_exact).max() < 2e-3 * scale
    assert np.abs(v - v_exact).max() < 2e-3 * scale


def test_perturbation_is_divergence_free_with_its_own_operators(channel):
    psi, _ = perturbation(channel)
    grid = channel.grid
    (u_face, v_face), (u, v) = face_velocities(psi, grid.dx, grid.dy)
    div = np.diff(u_face, axis=1) / grid.dx + np.diff(v_face, axis=0) / grid.dy
    speed = float(np.sqrt(np.mean(u**2 + v**2)))
    assert speed > 0
    assert np.abs(div).max() < 1e-12 * speed / grid.dx


def test_perturbation_is_divergence_free_by_an_independent_central_difference(channel):
    """np.gradient on the cell-centre velocities, away from the bank cells. Measured: RMS of
    ∇·δw times W over RMS |δw| is 0.02 in the 4 m channel (its velocity gradients, by the same
    measure, 1.5) and 0.002 without banks at σ/dx = 20; the tolerances are 0.05 and 0.01."""
    psi, width = perturbation(channel)
    grid, hazard = channel.grid, channel.hazard()
    _, (u, v) = face_velocities(psi, grid.dx, grid.dy)
    div = np.gradient(u, grid.dx, axis=1) + np.gradient(v, grid.dy, axis=0)
    shear = np.gradient(u, grid.dy, axis=0)
    d = ndimage.distance_transform_edt(~hazard, sampling=(grid.dy, grid.dx))
    inner = water(channel) & (d > 3 * grid.dx)
    speed = np.sqrt(np.mean(u[inner] ** 2 + v[inner] ** 2))
    assert np.sqrt(np.mean(div[inner] ** 2)) * width / speed < 0.05
    assert np.sqrt(np.mean(shear[inner] ** 2)) * width / speed > 0.5  # it is not just flat
    # A smooth case: no banks, σ = 100 m on a 5 × 4 m grid.
    free = Grid(32610, 600000.0, 4200000.0, 5.0, 4.0, 200, 200)
    psi = stream_perturbation(
        free, np.zeros(free.shape, bool), np.random.default_rng(2), width=200.0
    )
    _, (u, v) = face_velocities(psi, free.dx, free.dy)
    div = np.gradient(u, free.dx, axis=1) + np.gradient(v, free.dy, axis=0)
    core = (slice(5, -5), slice(5, -5))
    speed = np.sqrt(np.mean(u**2 + v**2))
    assert np.sqrt(np.mean(div[core] ** 2)) * 200.0 / speed < 0.01


def test_no_perturbation_crosses_a_bank(channel):
    psi, _ = perturbation(channel)
    grid, hazard = channel.grid, channel.hazard()
    (u_face, v_face), (u, v) = face_velocities(psi, grid.dx, grid.dy)
    # ψ is 0 on every corner of a hazard cell: no flux through any face of one ...
    corners = np.zeros(psi.shape, bool)
    for dj in (0, 1):
        for di in (0, 1):
            corners[dj : dj + grid.ny, di : di + grid.nx] |= hazard
    assert (psi[corners] == 0).all()
    assert (psi[~corners] != 0).mean() > 0.99
    east_faces = np.zeros(u_face.shape, bool)
    east_faces[:, :-1] |= hazard
    east_faces[:, 1:] |= hazard
    north_faces = np.zeros(v_face.shape, bool)
    north_faces[:-1, :] |= hazard
    north_faces[1:, :] |= hazard
    assert (u_face[east_faces] == 0).all() and (v_face[north_faces] == 0).all()
    assert (u[hazard] == 0).all() and (v[hazard] == 0).all()
    # ... and the channel's banks run north-south: the cross-bank (x) component vanishes on
    # the last water column beside them, while the along-bank one does not.
    beside = water(channel) & ndimage.binary_dilation(hazard) & ~hazard
    assert np.abs(u[beside]).max() < 0.05 * np.abs(v[beside]).max()
    # No net discharge through any cross-section: the sum of δv along a row is 0.
    wet = water(channel)
    rows = np.flatnonzero(wet.any(axis=1))
    assert np.abs(np.where(wet, v, 0.0)[rows].sum(axis=1) * grid.dx).max() < 1e-12


def test_true_current_scales_the_discharge_and_adds_the_rms_asked(channel):
    window, grid, hazard = channel.windows[0], channel.grid, channel.hazard()
    beyond, wet = channel.beyond_reach(), water(channel)
    rms = lambda a, b: float(np.sqrt(np.mean(a[wet] ** 2 + b[wet] ** 2)))  # noqa: E731
    signs = set()
    for seed in range(6):
        u, v = true_current(grid, window.u, window.v, hazard, 0.2, seed, beyond=beyond)
        again = true_current(grid, window.u, window.v, hazard, 0.2, seed, beyond=beyond)
        np.testing.assert_array_equal(u, again[0])
        # The channel's modelled current is uniform: the mean of the perturbation's v over a
        # cross-section is 0, so the scaled discharge is the row mean.
        factor = v[wet].sum() / window.v[wet].sum()
        assert factor == pytest.approx(1.2, abs=1e-9) or factor == pytest.approx(0.8, abs=1e-9)
        factor = 1.0 + 0.2 if factor > 1 else 1.0 - 0.2
        signs.add(factor)
        du, dv = u - factor * window.u, v - factor * window.v
        assert rms(du, dv) == pytest.approx(0.2 * rms(window.u, window.v), rel=1e-9)
        assert (du[hazard] == 0).all() and (dv[hazard] == 0).all()
    assert signs == {1.0 - 0.2, 1.0 + 0.2}  # seeded: both signs occur over a few seeds
    other = true_current(grid, window.u, window.v, hazard, 0.2, 7, beyond=beyond)[0]
    assert not np.array_equal(other, true_current(grid, window.u, window.v, hazard, 0.2, 8)[0])
    u, v = true_current(grid, window.u, window.v, hazard, 0.0, 3, beyond=beyond)
    assert u is not None and np.array_equal(u, window.u) and np.array_equal(v, window.v)
    with pytest.raises(InvalidInput, match="current_error"):
        true_current(grid, window.u, window.v, hazard, float("nan"), 0)


def test_the_demo_perturbation_keeps_out_of_its_banks_and_islands():
    demo = Mission.from_scenario(get_scenario("demo"))
    grid, hazard, wet = demo.grid, demo.hazard(), water(demo)
    psi, width = perturbation(demo, seed=4)
    assert 100.0 < width < 300.0  # the widest channel of the fork
    (u_face, v_face), (u, v) = face_velocities(psi, grid.dx, grid.dy)
    assert (u[hazard] == 0).all() and (v[hazard] == 0).all()
    div = np.diff(u_face, axis=1) / grid.dx + np.diff(v_face, axis=0) / grid.dy
    assert np.abs(div).max() < 1e-12 * np.sqrt(np.mean(u[wet] ** 2 + v[wet] ** 2)) / grid.dx
    # Each land piece (banks and the island between the branches) is one level of ψ, 0: no
    # perturbation water goes round it, so the split between the branches is the model's.
    _, pieces = ndimage.label(hazard)
    assert pieces >= 3
    window = demo.windows[0]
    u2, v2 = true_current(grid, window.u, window.v, hazard, 0.2, 0, beyond=demo.beyond_reach())
    assert np.isfinite(u2).all() and np.isfinite(v2).all()
    assert (u2[hazard] == pytest.approx(0.8 * window.u[hazard], abs=0)) or (
        u2[hazard] == pytest.approx(1.2 * window.u[hazard], abs=0)
    )


# -- the stress options in rollouts ---------------------------------------------------------------


@pytest.mark.parametrize("disturbance", ["constant", "gusty", "worst"])
def test_wind_speed_is_the_simulated_disturbance_not_the_design_bound(
    channel, channel_files, disturbance
):
    # Passive drifters: with the uniform 0.6 m/s current removed they move with the wind only.
    for speed in (0.0, 0.25):
        result = run(
            channel, channel_files, controlled=False, disturbance=disturbance, b_max=speed,
            max_time=100.0, gps_sigma=0.0,
        )  # fmt: skip
        steps = np.diff(result.positions[:, ~result.beached], axis=0) / 2.0
        wind = np.hypot(steps[..., 0], steps[..., 1] + 0.6)
        assert np.nanmax(wind) <= speed * 1.05 + 0.002
        if speed and disturbance != "gusty":
            assert np.nanmax(wind) >= 0.9 * speed  # reaches the speed asked (2.5 × b̄)
        assert channel.b_max == 0.1


def test_control_period_spaces_the_fixes(channel, channel_files):
    result = run(channel, channel_files, fix_interval=10.0, max_time=300.0)
    np.testing.assert_allclose(np.diff(result.times), 10.0)
    half = run(channel, channel_files, fix_interval=0.5, dt=0.5, max_time=20.0)
    np.testing.assert_allclose(np.diff(half.times), 0.5)


def test_gps_sigma_is_seeded_and_changes_the_controller_s_view(channel, channel_files):
    quiet = run(channel, channel_files, disturbance="worst", gps_sigma=0.0, max_time=1200.0)
    noisy = run(channel, channel_files, disturbance="worst", gps_sigma=25.0, max_time=1200.0)
    again = run(channel, channel_files, disturbance="worst", gps_sigma=25.0, max_time=1200.0)
    np.testing.assert_array_equal(noisy.positions, again.positions)
    assert not np.array_equal(quiet.actuating, noisy.actuating)
    np.testing.assert_array_equal(quiet.positions[0], noisy.positions[0])  # same launch


def test_actuator_lag_delivers_the_exact_first_order_response(channel):
    """Full thrust east from rest in still water, no wind: after t seconds the drifter has
    moved ā (t − τ (1 − e^{−t/τ})), whatever the step; τ → 0 is today's instant thrust."""
    grid = channel.grid
    still = np.zeros(grid.shape)
    start = np.array([[channel.launch[0][0], channel.launch[0][1]]])
    thrust = np.array([[0.45, 0.0]])

    def calm(pos, t):
        return np.zeros_like(pos)

    for tau, step in ((30.0, 1.0), (30.0, 0.25), (7.0, 1.0)):
        pos, delivered = start.copy(), np.zeros((1, 2))
        decay, mean = math.exp(-step / tau), -math.expm1(-step / tau) * tau / step
        for k in range(int(60 / step)):
            held = thrust + (delivered - thrust) * mean
            delivered = thrust + (delivered - thrust) * decay
            pos = rk4_step(grid, still, still, pos, held, calm, k * step, step)
        exact = 0.45 * (60.0 - tau * (1 - math.exp(-60.0 / tau)))
        assert pos[0, 0] - start[0, 0] == pytest.approx(exact, rel=1e-9)


def test_actuator_response_in_a_rollout(channel, channel_files):
    instant = run(channel, channel_files, disturbance="worst", max_time=1500.0)
    tiny = run(channel, channel_files, disturbance="worst", max_time=1500.0, actuator_response=1e-6)
    np.testing.assert_allclose(tiny.positions, instant.positions, atol=1e-3)
    # A response far slower than the danger region's 300 s: the motors barely help.
    slow = run(
        channel, channel_files, disturbance="worst", max_time=1500.0, actuator_response=3600.0
    )
    assert not instant.beached.any()
    assert slow.beached.sum() >= 3
    assert slow.actuating.any()  # it was commanded on, the thrust just did not come


def test_current_error_changes_the_river_not_the_draws(channel, channel_files):
    exact = run(channel, channel_files, controlled=False, b_max=0.0, max_time=600.0)
    off = run(
        channel, channel_files, controlled=False, b_max=0.0, max_time=600.0, current_error=0.3
    )
    np.testing.assert_array_equal(exact.positions[0], off.positions[0])  # same launch
    travelled = exact.positions[-1, :, 1] - exact.positions[0, :, 1]
    np.testing.assert_allclose(travelled, -0.6 * exact.times[-1], atol=1.0)
    moved = off.positions[-1, :, 1] - off.positions[0, :, 1]
    assert np.abs(moved - travelled).max() > 30.0  # 0.6 ± 0.18 m/s plus the perturbation


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("b_max", -0.1, "wind speed b_max"),
        ("b_max", float("nan"), "wind speed b_max"),
        ("b_max", 1e9, "wind speed b_max"),
        ("b_max", "0.1", "wind speed b_max must be a number"),
        ("current_error", -0.2, "current_error"),
        ("current_error", 1.5, "current_error"),
        ("current_error", float("inf"), "current_error"),
        ("current_error", True, "current_error must be a number"),
        ("gps_sigma", -1.0, "gps_sigma"),
        ("gps_sigma", float("nan"), "gps_sigma"),
        ("gps_sigma", 1e6, "gps_sigma"),
        ("fix_interval", 0.0, "control period"),
        ("fix_interval", -2.0, "control period"),
        ("fix_interval", float("nan"), "control period"),
        ("fix_interval", 1e5, "control period"),
        ("actuator_response", -1.0, "actuator_response"),
        ("actuator_response", float("nan"), "actuator_response"),
        ("actuator_response", 1e9, "actuator_response"),
        ("actuator_response", None, "actuator_response must be a number"),
    ],
)
def test_stress_options_are_checked(channel, field, value, words):
    with pytest.raises(InvalidInput, match=words):
        channel_fleet(channel, **{field: value})


def test_a_control_period_shorter_than_the_step_is_named(channel):
    with pytest.raises(InvalidInput, match="fix_interval \\(the control period\\)"):
        channel_fleet(channel, fix_interval=0.5)  # dt is 1 s


# -- the robustness margin ------------------------------------------------------------------------


def test_bisection_finds_a_threshold_with_a_monotone_bracket():
    threshold = 0.1234
    margin = bisect_margin(lambda w: int(w > threshold), 0.55, MARGIN_TOLERANCE)
    assert margin.margin_m_s <= threshold < margin.beached_above_m_s
    assert margin.beached_above_m_s - margin.margin_m_s <= MARGIN_TOLERANCE
    assert not margin.capped and not margin.beached_without_wind
    assert len(margin.probes) == 1 + math.ceil(math.log2(0.55 / MARGIN_TOLERANCE))
    passed = [w for w, n in margin.probes if n == 0]
    failed = [w for w, n in margin.probes if n > 0]
    assert max(passed) == margin.margin_m_s and min(failed) == margin.beached_above_m_s
    assert max(passed) < min(failed)  # what passed lies below all that failed
    # Monotone in the outcome: a lower threshold never gives a higher margin.
    margins = [
        bisect_margin(lambda w, t=t: int(w > t), 0.55, MARGIN_TOLERANCE).margin_m_s
        for t in np.linspace(0.0, 0.5, 41)
    ]
    assert all(a <= b for a, b in itertools.pairwise(margins))


def test_bisection_ends_capped_at_zero_and_on_a_tried_bracket():
    capped = bisect_margin(lambda w: 0, 0.55, MARGIN_TOLERANCE)
    assert capped.capped and capped.margin_m_s == 0.55 and capped.beached_above_m_s is None
    assert len(capped.probes) == 1
    always = bisect_margin(lambda w: 3, 0.55, MARGIN_TOLERANCE)
    assert always.beached_without_wind and always.margin_m_s == 0.0
    assert always.probes[-1] == (0.0, 3)
    # A threshold below the tolerance: 0 must be tried, and it passes.
    low = bisect_margin(lambda w: int(w > 0.001), 0.55, MARGIN_TOLERANCE)
    assert low.margin_m_s == 0.0 and not low.beached_without_wind and low.probes[-1] == (0.0, 0)
    # Not monotone (beaches only between 0.2 and 0.3): still a bracket actually run.
    odd = bisect_margin(lambda w: int(0.2 < w < 0.3 or w > 0.5), 0.55, MARGIN_TOLERANCE)
    tried = dict(odd.probes)
    assert tried[odd.margin_m_s] == 0 and tried[odd.beached_above_m_s] > 0


def test_robustness_margin_brackets_the_first_beaching(channel, channel_files):
    """On the channel: full rollouts (not stopped at the first beaching) confirm the bracket —
    none beached at the margin, one at least at the bracket's top (within the tolerance above
    it) — and the outcome is monotone at a coarser scale: none at half the margin, some at
    1.25 times it. (Not at every scale: with the policies of commit 56a3fc2 this 6-drifter
    fleet beached one at 0.375 m/s and none from 0.38 to 0.395 m/s; see docs/status.md, Known
    limits.)
    The margin may lie just above ā here: the banks are straight and the current carries the
    drifters out before a wind barely stronger than the motors pushes them across."""
    window = channel.windows[0]
    base = channel_fleet(channel, disturbance="constant", max_time=1800.0)
    margin = robustness_margin(
        channel.grid, window.u, window.v, channel_files, channel.hazard(),
        channel.branch_masks(), base, beyond=channel.beyond_reach(),
    )  # fmt: skip
    assert not margin.capped and not margin.beached_without_wind
    assert margin.upper_m_s == pytest.approx(channel.a_max + channel.b_max)
    assert channel.b_max <= margin.margin_m_s < margin.upper_m_s
    assert 0 < margin.beached_above_m_s - margin.margin_m_s <= MARGIN_TOLERANCE
    passed = [w for w, n in margin.probes if n == 0]
    failed = [w for w, n in margin.probes if n > 0]
    assert max(passed) == margin.margin_m_s < min(failed) == margin.beached_above_m_s

    def beached(speed):
        return run(
            channel, channel_files, disturbance="worst", b_max=speed, max_time=1800.0
        ).beached.sum()

    assert beached(margin.margin_m_s) == 0
    assert beached(margin.beached_above_m_s) >= 1
    assert beached(0.5 * margin.margin_m_s) == 0
    assert beached(1.25 * margin.margin_m_s) >= 1


def test_the_margin_keeps_every_other_setting(channel, channel_files, monkeypatch):
    """Every rollout of the bisection is the caller's configuration (seed, fleet, current
    error, GPS noise, control period, actuator response, duration) but for the worst-case wind
    and its speed, stops at its first beaching, and runs in the one world (true current,
    decoded policies) built for them all."""
    from app.core import simulate

    seen = []
    real = simulate._rollout

    def spy(*args, **kwargs):
        seen.append((args[1], args[4], kwargs))
        return real(*args, **kwargs)

    monkeypatch.setattr(simulate, "_rollout", spy)
    window = channel.windows[0]
    stressed = channel_fleet(
        channel, disturbance="gusty", seed=9, gps_sigma=10.0, fix_interval=10.0,
        current_error=0.3, actuator_response=20.0, max_time=1800.0,
    )  # fmt: skip
    margin = robustness_margin(
        channel.grid, window.u, window.v, channel_files, channel.hazard(),
        channel.branch_masks(), stressed, beyond=channel.beyond_reach(),
    )  # fmt: skip
    assert len(seen) == len(margin.probes) >= 7
    assert len({id(world) for world, _, _ in seen}) == 1
    for (_, trial, kwargs), (speed, _) in zip(seen, margin.probes, strict=True):
        assert trial == dataclasses.replace(stressed, disturbance="worst", b_max=speed)
        assert kwargs["stop_on_beach"] and kwargs["controlled"]
    monkeypatch.undo()
    confirm = simulate_fleet(
        channel.grid, window.u, window.v, channel_files, channel.hazard(),
        channel.branch_masks(),
        dataclasses.replace(stressed, disturbance="worst", b_max=margin.margin_m_s),
        beyond=channel.beyond_reach(),
    )  # fmt: skip
    assert not confirm.beached.any()


def test_margin_is_zero_when_a_drifter_beaches_without_wind(channel, channel_files):
    window = channel.windows[0]
    (xa, ya), (xb, yb) = channel.launch
    # A launch line in the west bank region (a hazard): the drifters beach at once, whatever
    # the wind.
    west = 0.5 * (xa + xb) - 57.0
    on_bank = dataclasses.replace(
        channel_fleet(channel), launch=((west - 1.0, ya), (west + 1.0, yb))
    )
    margin = robustness_margin(
        channel.grid, window.u, window.v, channel_files, channel.hazard(),
        channel.branch_masks(), on_bank, beyond=channel.beyond_reach(),
    )  # fmt: skip
    assert margin.beached_without_wind and margin.margin_m_s == 0.0
    assert margin.probes[-1][0] == 0.0 and margin.probes[-1][1] >= 1
    assert all(n >= 1 for _, n in margin.probes)
