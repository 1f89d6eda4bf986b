"""The safety certificate of ``V_shore`` and the default solver it certifies.

Three independent references: analytic beaching times (a straight channel, a circular basin in
solid-body rotation), a second trajectory integrator written here (numpy, scipy's
``RegularGridInterpolator``, fixed-step RK4: no code shared with ``app.core.certificate``), and
random rivers (hypothesis) with forks, islands, currents weaker and stronger than the push,
and rotation.
"""

import datetime as dt

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from scipy.interpolate import RegularGridInterpolator
from shapely.geometry import LineString, Point

from app.core.certificate import SLACK, achieved_beaching_times, is_violation
from app.core.mission import Mission
from app.core.policy import HORIZON_FACTOR, build_policy, shore_times
from app.core.scenarios import DEMO, get_scenario

NOW = dt.datetime(2026, 12, 20, tzinfo=dt.UTC)
A_PUSH = 0.1


def _grid_xy(shape, h):
    ny, nx = shape
    return np.meshgrid(np.arange(nx) * h, np.arange(ny) * h)


def independent_beaching_times(starts, shore_sdf, u, v, h, a_push, horizon, strategies):
    """Beaching times of push strategies from ``starts`` (rows, cols), fixed-step RK4.

    ``strategies`` are callables ``(x, y) -> (px, py)`` giving unit push directions at points in
    metres. Returns, per start, the smallest time at which the interpolated SDF reaches 0 (inf
    if the trajectory leaves the grid or passes ``horizon`` first).
    """
    ny, nx = shore_sdf.shape
    axes = (np.arange(ny) * h, np.arange(nx) * h)
    fields = [RegularGridInterpolator(axes, f, bounds_error=False) for f in (u, v, shore_sdf)]
    wu, wv, sdf = fields
    rows, cols = starts
    best = np.full(rows.size, np.inf)
    dt_ = 0.25 * h / (float(np.hypot(u, v).max()) + a_push)
    for push in strategies:

        def rate(x, y, push=push):
            pts = np.column_stack([y, x])
            px, py = push(x, y)
            return wu(pts) + a_push * px, wv(pts) + a_push * py

        x, y = cols * h, rows * h
        alive = np.ones(rows.size, bool)
        d = sdf(np.column_stack([y, x]))
        t = 0.0
        while alive.any() and t < horizon:
            k1 = rate(x, y)
            k2 = rate(x + 0.5 * dt_ * k1[0], y + 0.5 * dt_ * k1[1])
            k3 = rate(x + 0.5 * dt_ * k2[0], y + 0.5 * dt_ * k2[1])
            k4 = rate(x + dt_ * k3[0], y + dt_ * k3[1])
            x = x + dt_ * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]) / 6
            y = y + dt_ * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]) / 6
            d_new = sdf(np.column_stack([y, x]))
            alive &= np.isfinite(d_new)  # NaN: left the grid
            hit = alive & (d_new <= 0)
            with np.errstate(invalid="ignore", divide="ignore"):
                when = t + dt_ * d / (d - d_new)
            best = np.where(hit, np.minimum(best, when), best)
            alive &= ~hit
            d = d_new
            t += dt_
    return best


def _towards_bank(shore_sdf, h):
    """The push down the SDF's gradient, as a strategy for the independent integrator."""
    gy, gx = np.gradient(shore_sdf, h)
    ny, nx = shore_sdf.shape
    axes = (np.arange(ny) * h, np.arange(nx) * h)
    fx = RegularGridInterpolator(axes, -gx, bounds_error=False, fill_value=0.0)
    fy = RegularGridInterpolator(axes, -gy, bounds_error=False, fill_value=0.0)

    def push(x, y):
        pts = np.column_stack([y, x])
        px, py = fx(pts), fy(pts)
        n = np.hypot(px, py)
        n[n == 0] = 1.0
        return px / n, py / n

    return push


def _bearing(angle):
    return lambda x, y: (np.full(x.shape, np.cos(angle)), np.full(x.shape, np.sin(angle)))


def _strategies(shore_sdf, h):
    """The independent integrator's strategies: toward the bank and eight fixed bearings."""
    return [_towards_bank(shore_sdf, h)] + [
        _bearing(a) for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)
    ]


RIVER_HORIZON = 600.0
"""Seconds to which the random and recorded rivers are solved and integrated."""


def _has_water_and_land(sdf):
    """Whether a drawn river has both (one that is all bank or all water has nothing to
    check)."""
    land = sdf <= 0
    return land.any() and not land.all()


def _solved_and_achieved(sdf, u, v, h):
    """``shore_times`` on a river and the certificate's achieved times against it (no reach
    ends: a trajectory stops only at the bank or the grid's edge)."""
    V = shore_times(sdf, u, v, A_PUSH, (h, h), horizon=RIVER_HORIZON)
    achieved, _ = achieved_beaching_times(
        V, sdf, u, v, A_PUSH, (h, h), horizon=RIVER_HORIZON, exited=np.zeros(sdf.shape, bool)
    )
    return V, achieved


# -- the certificate's integrator against analytic beaching times ---------------------------


def test_achieved_times_are_the_exact_times_in_a_rotating_basin():
    """A circular basin (radius R) in solid-body rotation, |w| up to twice the push: rotation
    is tangential, so pushing straight outward beaches in exactly (R − r)/ā, and nothing does
    it sooner. The certificate must find that time (the toward-bank strategy) and never less."""
    h, R = 4.0, 200.0
    shape = (121, 121)
    X, Y = _grid_xy(shape, h)
    cx = cy = 240.0
    r = np.hypot(X - cx, Y - cy)
    omega = 2 * A_PUSH / R  # |w| = 0.2 m/s at the bank
    u, v = -omega * (Y - cy), omega * (X - cx)
    sdf = R - r  # ≤ 0 outside the basin: T_shore
    exact = np.maximum(R - r, 0.0) / A_PUSH
    over = exact + 60.0  # a solver 60 s too optimistic everywhere
    achieved, _ = achieved_beaching_times(
        over, sdf, u, v, A_PUSH, (h, h), horizon=5000.0, exited=np.zeros(shape, bool)
    )
    inside = (r < R - 2 * h) & (r > 2 * h)
    assert np.isfinite(achieved[inside]).all(), "every over-estimate is beaten"
    np.testing.assert_allclose(achieved[inside], exact[inside], rtol=0.002, atol=0.2)
    assert is_violation(over, achieved)[inside].all()


def test_achieved_times_in_a_straight_channel_never_beat_the_exact_time(channel):
    """Current along the banks: the push straight across is optimal, time (54 − |x|)/ā."""
    from tests.support.missions import local_xy

    window = channel.windows[0]
    targets = channel.targets(channel.path_choices["only"], window)
    x, y = local_xy(channel)
    exact = (54.0 - np.abs(x)) / channel.a_push
    lands_inside = (y - 0.6 * exact > 40.0) & (np.abs(x) < 52.0) & (y < 960.0)
    achieved, _ = achieved_beaching_times(
        np.where(lands_inside, exact + 30.0, 0.0), targets.shore_sdf, window.u, window.v,
        channel.a_push, channel.grid.spacing, horizon=2000.0, exited=channel.beyond_reach(),
    )  # fmt: skip
    assert np.isfinite(achieved[lands_inside]).all()
    assert np.all(achieved[lands_inside] >= exact[lands_inside] * (1 - SLACK[0]) - SLACK[1])
    np.testing.assert_allclose(achieved[lands_inside], exact[lands_inside], rtol=0.01, atol=1.0)


def test_long_strides_never_jump_over_a_thin_pier():
    """A pier 1.5 cells thick across a 1 m/s current running straight at it: pushing with the
    current beaches in exactly (distance to the pier) / (|w| + ā), from every cell upstream.
    Far from it the integrator strides several cells, longer than the pier is thick; if a step
    could jump over it, the drifter would be carried past and out of the grid."""
    h = 4.0
    shape = (9, 121)
    X, _ = _grid_xy(shape, h)
    west, east = 300.0, 306.0
    sdf = np.where(
        X < west, west - X, np.where(X > east, X - east, -np.minimum(X - west, east - X))
    )
    u, v = np.full(shape, 1.0), np.zeros(shape)
    exact = (west - X) / (1.0 + A_PUSH)
    upstream = X <= west - 2 * h
    achieved, _ = achieved_beaching_times(
        np.where(upstream, exact + 30.0, 0.0), sdf, u, v, A_PUSH, (h, h), horizon=5000.0,
        exited=np.zeros(shape, bool),
    )  # fmt: skip
    assert np.isfinite(achieved[upstream]).all(), "a trajectory passed the pier"
    np.testing.assert_allclose(achieved[upstream], exact[upstream], rtol=SLACK[0], atol=SLACK[1])


def test_a_correct_value_is_left_alone():
    """No strategy beats the exact time, so an exact ``V_shore`` is not touched."""
    h, R = 4.0, 200.0
    shape = (121, 121)
    X, Y = _grid_xy(shape, h)
    r = np.hypot(X - 240.0, Y - 240.0)
    zero = np.zeros(shape)
    exact = np.maximum(R - r, 0.0) / A_PUSH
    achieved, _ = achieved_beaching_times(
        exact, R - r, zero, zero, A_PUSH, (h, h), horizon=5000.0, exited=np.zeros(shape, bool)
    )
    assert not is_violation(exact, achieved).any()


# -- the default method passes before repair, on the demo and on random rivers ---------------


@pytest.fixture(scope="module")
def demo():
    return Mission.from_scenario(DEMO, resolution=4.0)


@pytest.mark.parametrize("window", ["ebb", "falling", "low"])  # rising: falling's discharge
@pytest.mark.parametrize("choice", ["main", "side"])
def test_every_demo_policy_is_certified_before_repair(demo, window, choice):
    policy = build_policy(demo, demo.window(window), demo.path_choices[choice], created=NOW)
    cert = policy.certificate
    assert cert.cells_checked > 10_000
    assert cert.violations == 0, f"V_shore over-estimates on {cert.violations} cells"
    assert cert.beachable_outside_danger == 0
    _check_independently(demo, demo.window(window), demo.path_choices[choice], policy)


def test_the_oxbow_is_certified_before_repair():
    """Our own river: paths that graze the pier and the bend's corners in a current up to 17×
    the push. Its worst policy (ebb, north) over-estimated on 78 cells with a margin of two
    cells crossed at the fastest speed; the margin at the local speed leaves none."""
    oxbow = Mission.from_scenario(get_scenario("oxbow"))
    window, choice = oxbow.window("ebb"), oxbow.path_choices["north"]
    policy = build_policy(oxbow, window, choice, created=NOW)
    assert policy.certificate.cells_checked > 10_000
    assert policy.certificate.violations == 0
    assert policy.certificate.beachable_outside_danger == 0
    _check_independently(oxbow, window, choice, policy)


def test_the_demo_at_2_m_is_certified_before_repair():
    fine = Mission.from_scenario(DEMO, resolution=2.0)
    policy = build_policy(fine, fine.window("ebb"), fine.path_choices["side"], created=NOW)
    assert policy.certificate.violations == 0
    assert policy.certificate.beachable_outside_danger == 0
    _check_independently(fine, fine.window("ebb"), fine.path_choices["side"], policy)


def test_the_fast_solver_is_caught_and_repaired(demo):
    """The fast solver over-estimates V_shore on the demo by hundreds of seconds (its heap
    budget freezes nodes): the certificate must say so, and repair every such cell."""
    window, choice = demo.window("ebb"), demo.path_choices["side"]
    policy = build_policy(demo, window, choice, created=NOW, method="fast")
    cert = policy.certificate
    # 528 cells by up to 203 s with the local-speed margin (2,700–3,200 with the earlier one)
    assert cert.violations > 100 and cert.worst_excess_s > 100.0
    assert not cert.ok
    _check_independently(demo, window, choice, policy)


def _check_independently(mission, window, choice, policy, samples=400):
    """Certified V_shore ≤ the independent integrator's push times on sampled safe cells, and
    every sampled cell it beaches within shore_s lies in D or L."""
    targets = mission.targets(choice, window)
    V = policy.data.V_shore
    safe = policy.data.safe & ~mission.beyond_reach() & (V > 0)
    rng = np.random.default_rng(0)
    cells = np.argwhere(safe)
    pick = cells[rng.choice(len(cells), size=min(samples, len(cells)), replace=False)]
    rows, cols = pick[:, 0], pick[:, 1]
    h = mission.grid.dx
    strategies = _strategies(targets.shore_sdf, h)
    sdf = np.where(mission.beyond_reach(), np.nan, targets.shore_sdf)  # leaving the reach
    T = independent_beaching_times(
        (rows, cols), sdf, window.u, window.v, h, mission.a_push,
        HORIZON_FACTOR * mission.shore_s, strategies,
    )  # fmt: skip
    stored = V[rows, cols]
    tol = SLACK[0] * T + SLACK[1]
    bad = np.isfinite(T) & (stored > T + tol)
    assert not bad.any(), f"{bad.sum()} sampled cells: V_shore {stored[bad][:5]} > T {T[bad][:5]}"
    soon = np.isfinite(T) & (T <= mission.shore_s - tol)
    covered = policy.danger_region | policy.target_region
    assert covered[rows[soon], cols[soon]].all(), "a cell beachable within shore_s is not in D"


RIVER_CELLS, RIVER_H = 96, 5.0


def river(xs, width, fork, island, speed, angle, omega, centre):
    """A river on a 5 m grid (see :func:`rivers`): the meandering channel through ``xs`` (m),
    ``fork`` ``None`` or (side ±1, where it leaves the channel 0–1, where it meets the edge
    0–1, width m), ``island`` ``None`` or (where along the channel 0–1, radius m), a uniform
    drift of ``speed`` (m/s) toward ``angle`` (rad) plus rotation ``omega`` (1/s) about
    ``centre`` (m), made tangential within 20 m of the banks."""
    n, h = RIVER_CELLS, RIVER_H
    size = n * h
    main = LineString([(xs[0], size + 20), (xs[1], 0.66 * size), (xs[2], 0.33 * size),
                       (xs[3], -20.0)])  # fmt: skip
    water = main.buffer(width / 2)
    if fork is not None:
        side, leave, meet, fork_width = fork
        start = main.interpolate(leave, normalized=True)
        end = (size / 2 + side * (size / 2 + 20), meet * size)
        water = water.union(LineString([start, end]).buffer(fork_width / 2))
    if island is not None:
        along, radius = island
        water = water.difference(Point(main.interpolate(along, normalized=True)).buffer(radius))
    X, Y = _grid_xy((n, n), h)
    distance = shapely.distance(water.boundary, shapely.points(X, Y))
    sdf = np.where(shapely.contains_xy(water, X, Y), distance, -distance)
    cx, cy = centre
    u = speed * np.cos(angle) - omega * (Y - cy)
    v = speed * np.sin(angle) + omega * (X - cx)
    gy, gx = np.gradient(sdf, h)
    norm = np.hypot(gx, gy)
    norm[norm == 0] = 1.0
    normal = (u * gx + v * gy) / norm
    taper = np.clip(1.0 - sdf / 20.0, 0.0, 1.0)
    return sdf, u - taper * normal * gx / norm, v - taper * normal * gy / norm, h


@st.composite
def rivers(draw):
    """A random river on a 5 m grid: a meandering channel (40–90 m wide) from the north edge
    to the south edge, maybe a fork to the east or west edge, maybe an island; banks as exact
    signed distances (as missions have them); a current of a uniform drift (0–3× the push, any
    direction) plus solid-body rotation (0–2× the push at 100 m from a random centre), made
    tangential within 20 m of the banks (no flow through a bank)."""
    size = RIVER_CELLS * RIVER_H
    xs = [draw(st.floats(0.25, 0.75)) * size for _ in range(4)]
    width = draw(st.floats(40.0, 90.0))
    fork = island = None
    if draw(st.booleans()):
        side = 1.0 if draw(st.booleans()) else -1.0
        fork = (side, draw(st.floats(0.3, 0.6)), draw(st.floats(0.1, 0.5)),
                draw(st.floats(30.0, 60.0)))  # fmt: skip
    if draw(st.booleans()):
        island = (draw(st.floats(0.3, 0.7)), draw(st.floats(6.0, 0.3 * width)))
    speed = draw(st.floats(0.0, 3.0)) * A_PUSH
    angle = draw(st.floats(0.0, 2 * np.pi))
    omega = draw(st.floats(-2.0, 2.0)) * A_PUSH / 100.0
    centre = draw(st.floats(0, size)), draw(st.floats(0, size))
    params = (xs, width, fork, island, speed, angle, omega, centre)
    note(f"river{params!r}")
    return river(*params)


@settings(
    max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(rivers())
def test_certified_values_stand_on_random_rivers(river):
    """The default solver, its margin and the repair give values that no trajectory of the
    independent integrator beats."""
    sdf, u, v, h = river
    if not _has_water_and_land(sdf):
        return
    V, achieved = _solved_and_achieved(sdf, u, v, h)
    certified = np.minimum(V, achieved)
    water = np.argwhere((sdf > 0) & (certified > 0))
    rng = np.random.default_rng(1)
    pick = water[rng.choice(len(water), size=min(150, len(water)), replace=False)]
    strategies = _strategies(sdf, h)
    T = independent_beaching_times((pick[:, 0], pick[:, 1]), sdf, u, v, h, A_PUSH,
                                   RIVER_HORIZON, strategies)  # fmt: skip
    stored = certified[pick[:, 0], pick[:, 1]]
    bad = np.isfinite(T) & (stored > T + SLACK[0] * T + SLACK[1])
    assert not bad.any(), f"certified {stored[bad][:5]} above achieved {T[bad][:5]}"


EDGE_RIVER = (
    [160.0, 120.0, 145.9150738138627, 248.6451966431218], 89.35107551396054, None, None,
    0.041893459462705535, 0.0, 0.0012074948495699456, (2.815379160573955, 0.005),
)  # fmt: skip
"""A river of a sample of the generator: rotation about the grid's south-west corner carries
the water out across the north edge at up to 0.6 m/s, past the channel's bank."""


def test_values_by_the_grid_edge_stand_before_repair():
    """Where the current crosses the grid's edge beside a bank, a drifter can hug the edge and
    beach on a path the grid's last rows do not resolve. Solved on the grid alone, 14 cells
    within 4 cells of the north edge of :data:`EDGE_RIVER` were over-estimated by up to 374 s;
    :func:`shore_times` pads the grid (``SHORE_PAD``), and neither the certificate nor this
    file's own integrator beats a value there before any repair."""
    sdf, u, v, h = river(*EDGE_RIVER)
    V, achieved = _solved_and_achieved(sdf, u, v, h)
    ny, nx = sdf.shape
    rows, cols = np.mgrid[0:ny, 0:nx]
    near_edge = np.minimum(np.minimum(rows, ny - 1 - rows), np.minimum(cols, nx - 1 - cols)) < 4
    beaten = np.isfinite(achieved) & is_violation(V, achieved)
    assert not (beaten & near_edge).any(), f"{(beaten & near_edge).sum()} edge cells beaten"
    starts = np.nonzero(near_edge & (sdf > 0))
    strategies = _strategies(sdf, h)
    T = independent_beaching_times(starts, sdf, u, v, h, A_PUSH, RIVER_HORIZON, strategies)
    stored = V[starts]
    assert np.isfinite(T).sum() > 50, "the case must beach drifters from beside the edge"
    bad = np.isfinite(T) & (stored > T + SLACK[0] * T + SLACK[1])
    assert not bad.any(), f"stored {stored[bad][:5]} above achieved {T[bad][:5]}"


def test_infinite_distances_survive_the_padding():
    """A shore covering the whole grid has the signed distance ``−inf`` (no boundary): its
    linear extension must stay ``−inf``, so every cell is beached at once, not an error."""
    shore = np.full((6, 7), -np.inf)
    still = np.zeros((6, 7))
    V = shore_times(shore, still, still, A_PUSH, (5.0, 5.0), horizon=100.0)
    assert V.shape == (6, 7) and np.all(V == 0.0)


@settings(
    max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(rivers())
def test_the_default_solve_passes_before_repair_on_random_rivers(river):
    """Issue 11's bar for the solve itself: no strategy of the certificate beats a value of
    :func:`shore_times` anywhere, before any repair. With the earlier margin (the time term
    alone, 1 % plus four cells) three samples of 400 such rivers had 68–302 cells beaten inside
    the rivers, by up to 153 s (land tips thinner than a cell, steep fronts)."""
    sdf, u, v, h = river
    if not _has_water_and_land(sdf):
        return
    V, achieved = _solved_and_achieved(sdf, u, v, h)
    beaten = np.isfinite(achieved) & is_violation(V, achieved)
    assert not beaten.any(), (
        f"{beaten.sum()} cells: stored {V[beaten][:5]} above achieved {achieved[beaten][:5]}"
    )
