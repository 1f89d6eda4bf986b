"""Conveyance-weighted synthetic flow: Manning's profile, the bend's outer half, conservation,
the depth model, and refusals of bad depth and roughness."""

import copy
import math

import numpy as np
import pytest

from app.core import errors
from app.core.flow import ChannelDepth, channel_depth, depth_from_points, stream_function_flow
from app.core.spec import build_mission, inputs_hash, scenario_spec
from tests.support.flows import branch_rows, fork
from tests.support.missions import channel_scenario

Q = 120.0  # m³/s


def _straight(ny=34, nx=50, banks_rows=(4, 30)):
    """A channel flowing east between land rows, with a cross-section h(y) that varies
    across it (deep in the south third, a shallow shelf in the north)."""
    water = np.zeros((ny, nx), dtype=bool)
    water[banks_rows[0] : banks_rows[1]] = True
    j = np.arange(ny, dtype=float)
    section = 0.5 + 6.0 * np.exp(-(((j - 12.0) / 6.0) ** 2)) + 0.02 * j
    return water, section


def test_straight_channel_has_the_manning_profile_and_keeps_the_discharge():
    """A straight reach of cross-section h(y) and roughness n(y) under one slope carries
    q ∝ h^{5/3}/n, so u = q/h ∝ h^{2/3}/n: the discrete solve is exact for it (the inflow edge
    gets the same profile), to round-off (stated tolerance 1e-9 relative)."""
    water, section = _straight()
    ny, nx = water.shape
    dx, dy = 2.0, 3.0
    depth = np.repeat(section[:, None], nx, axis=1)
    n = np.repeat((0.03 + 0.001 * np.arange(ny))[:, None], nx, axis=1)
    flow = stream_function_flow(water, (dx, dy), Q, depth, {(0, 0): 0.0, (ny - 1, 0): 1.0},
                                manning_n=n)  # fmt: skip
    rows = np.flatnonzero(water[:, 0])
    expected = section[rows] ** (2 / 3) / n[rows, 0]
    for col in (0, 7, 25, nx - 1):
        u = flow.u[rows, col]
        np.testing.assert_allclose(u / expected, (u / expected).mean(), rtol=1e-9)
        assert float(np.sum(u * section[rows]) * dy) == pytest.approx(Q, rel=1e-12)
    assert np.abs(flow.v).max() <= 1e-9 * np.abs(flow.u).max()
    # The deepest row is the fastest, and far faster than the shallow shelf: not potential flow.
    fastest = rows[np.argmax(flow.u[rows, 25])]
    assert fastest == rows[np.argmax(section[rows] ** (2 / 3) / n[rows, 0])]
    assert flow.u[rows, 25].max() / flow.u[rows, 25].min() > 3.0


def test_north_flowing_channel_has_the_manning_profile_across_x():
    """The same check with the axes swapped (flow north, h(x), dx ≠ dy), so an exchanged x/y
    face weight cannot pass."""
    water, section = _straight()
    water, ny, nx = water.T.copy(), water.shape[1], water.shape[0]
    depth = np.repeat(section[None, :], ny, axis=0)
    flow = stream_function_flow(water, (3.0, 2.0), Q, depth, {(0, nx - 1): 0.0, (0, 0): 1.0})
    cols = np.flatnonzero(water[0])
    expected = section[cols] ** (2 / 3)
    for row in (0, 20, ny - 1):
        v = flow.v[row, cols]
        np.testing.assert_allclose(v / expected, (v / expected).mean(), rtol=1e-9)
        assert float(np.sum(v * section[cols]) * 3.0) == pytest.approx(Q, rel=1e-12)
    assert np.all(flow.v[:, cols] > 0)


def test_uniform_depth_in_any_form_is_exactly_the_potential_flow():
    water, banks = fork()
    potential = stream_function_flow(water, 10.0, 300.0, 3.0, banks)
    for depth in (np.full(water.shape, 3.0), ChannelDepth(3.0, 3.0, 1.0)):
        same = stream_function_flow(water, 10.0, 300.0, depth, banks, manning_n=0.035)
        np.testing.assert_array_equal(same.u, potential.u)
        np.testing.assert_array_equal(same.v, potential.v)
        np.testing.assert_array_equal(same.psi, potential.psi)


R1, R2 = 40.0, 80.0


@pytest.fixture(scope="module")
def annulus():
    """A half-annulus bend flowing clockwise (east along the top: ψ = 0 on the inner bank, 1
    on the outer) between radii 40 and 80 m, 1 m cells, centred on the grid's south edge."""
    y, x = (np.mgrid[0:100, 0:200] + 0.5) * 1.0
    x -= 100.0
    r, theta = np.hypot(x, y), np.arctan2(y, x)
    water = (r > R1) & (r < R2)
    return water, r, theta, {(0, 100): 0.0, (99, 0): 1.0}


def _halves(flow, water, r, theta):
    """Discharge (m³/s) through the inner and outer half of the section at the bend's apex
    (the column at θ = 90°, counted eastward, downstream)."""
    col = 100
    rows = np.flatnonzero(water[:, col])
    h = flow.depth[rows, col] if flow.depth is not None else flow.reference_depth
    q = flow.u[rows, col] * h * flow.dy
    mid = 0.5 * (R1 + R2)
    return float(q[r[rows, col] < mid].sum()), float(q[r[rows, col] > mid].sum())


def test_bend_outer_half_carries_more_with_the_depth_model(annulus):
    water, r, theta, banks = annulus
    uniform = stream_function_flow(water, 1.0, Q, 4.0, banks)
    inner, outer = _halves(uniform, water, r, theta)
    # Potential flow: ψ ∝ ln r, the inner half carries ln(1.5)/ln(2) = 58.5 % of Q.
    assert inner + outer == pytest.approx(Q, rel=1e-9)
    assert inner / Q == pytest.approx(math.log(1.5) / math.log(2), abs=0.01)

    deep = stream_function_flow(water, 1.0, Q, ChannelDepth(5.0, 1.0, 1.0), banks)
    inner, outer = _halves(deep, water, r, theta)
    assert inner + outer == pytest.approx(Q, rel=1e-9)
    assert outer > 1.3 * inner
    # The thalweg is in the outer half all round the bend's middle, and the fastest water
    # of the apex section moves from the inner bank (potential flow) out to the centreline:
    # u ∝ h^{2/3}/r here, and a bend this tight (radius 1.5 widths) keeps the 1/r.
    mid = water & (np.abs(theta - np.pi / 2) < 0.6)
    for t in np.linspace(np.pi / 2 - 0.5, np.pi / 2 + 0.5, 5):
        ray = mid & (np.abs(theta - t) < 0.02)
        assert r[ray][np.argmax(deep.depth[ray])] > 0.5 * (R1 + R2) + 5.0
    apex = water & (np.abs(theta - np.pi / 2) < 0.05)
    fastest = r[apex][np.argmax(np.hypot(deep.u, deep.v)[apex])]
    assert r[apex][np.argmax(np.hypot(uniform.u, uniform.v)[apex])] < R1 + 3.0
    assert fastest > 0.5 * (R1 + R2) - 3.0

    # Without the bend shift the section is symmetric and the bend's geometry wins again.
    symmetric = stream_function_flow(water, 1.0, Q, ChannelDepth(5.0, 1.0, 0.0), banks)
    inner, outer = _halves(symmetric, water, r, theta)
    assert inner > outer


def test_depth_model_is_symmetric_in_a_straight_reach():
    water = np.zeros((40, 80), dtype=bool)
    water[5:35] = True
    flow = stream_function_flow(water, 2.0, Q, ChannelDepth(6.0, 1.0, 1.0), {(0, 0): 0, (39, 0): 1})
    section = flow.depth[5:35, 40]
    np.testing.assert_allclose(section, section[::-1], rtol=1e-6)
    assert section.max() > 5.9 and section.min() < 1.5
    # No open-end effect: the section at the inflow edge is the one in the middle.
    np.testing.assert_allclose(flow.depth[5:35, 0], section, rtol=1e-6)


def test_discharge_is_divergence_free_and_zero_through_land_with_the_depth_model():
    water, banks = fork()
    flow = stream_function_flow(water, 10.0, 300.0, ChannelDepth(6.0, 0.8, 1.5), banks)
    qx, qy = flow.face_discharges()
    div = np.diff(qx, axis=1) / flow.dx + np.diff(qy, axis=0) / flow.dy
    assert np.abs(div).max() <= 1e-12 * np.abs(qx).max() / flow.dx
    land = ~water
    across_x = qx[:, 1:-1][land[:, :-1] != land[:, 1:]]
    across_y = qy[1:-1, :][land[:-1, :] != land[1:, :]]
    assert across_x.size > 50 and across_y.size > 50
    assert np.abs(across_x).max() <= 1e-12 * np.abs(qx).max()
    assert np.abs(across_y).max() <= 1e-12 * np.abs(qx).max()
    assert not np.any(flow.u[land]) and not np.any(flow.v[land])
    u_face, v_face = flow.face_velocities()
    h = flow.depth
    hx = np.concatenate([h[:, :1], 0.5 * (h[:, 1:] + h[:, :-1]), h[:, -1:]], axis=1)
    hy = np.concatenate([h[:1], 0.5 * (h[1:] + h[:-1]), h[-1:]], axis=0)
    np.testing.assert_allclose(u_face * hx, qx, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(v_face * hy, qy, rtol=1e-12, atol=1e-12)
    # The branches still carry the bank fractions' shares (0.8 south, 0.2 north), exactly.
    for col in (85, 120, 149):
        south, north = branch_rows(water, col)
        q = flow.u[:, col] * flow.depth[:, col] * flow.dy
        assert float(q[south][water[south, col]].sum()) == pytest.approx(240.0, rel=1e-9)
        assert float(q[north][water[north, col]].sum()) == pytest.approx(60.0, rel=1e-9)
    assert np.nanmin(flow.depth[water]) >= 0.8 and np.nanmax(flow.depth[water]) <= 6.0


def test_channel_depth_is_the_same_for_any_discharge_sign():
    water, banks = fork()
    ebb = stream_function_flow(water, 10.0, 1.0, 3.0, banks)
    flood = stream_function_flow(water, 10.0, -7.0, 3.0, banks)
    model = ChannelDepth(6.0, 1.0, 1.0)
    np.testing.assert_allclose(
        channel_depth(water, 10.0, ebb, model), channel_depth(water, 10.0, flood, model),
        rtol=1e-9, equal_nan=True,
    )  # fmt: skip


def _bad(depth=None, manning_n=1.0):
    water = np.zeros((9, 9), dtype=bool)
    water[2:7] = True
    depth = np.full((9, 9), 2.0) if depth is None else depth
    return stream_function_flow(water, 1.0, 1.0, depth, {(0, 0): 0, (8, 0): 1},
                                manning_n=manning_n)  # fmt: skip


def _with(value, at=(4, 4), shape=(9, 9)):
    a = np.full(shape, 2.0)
    a[at] = value
    return a


@pytest.mark.parametrize(
    ("kwargs", "error", "words"),
    [
        (dict(depth=_with(-1.0)), errors.InvalidFlow, r"depth must be .*> 0.*\(row 4, col 4\)"),
        (dict(depth=_with(0.0)), errors.InvalidFlow, r"depth must be a finite number > 0"),
        (dict(depth=_with(np.nan)), errors.InvalidFlow, r"depth .* e\.g\. nan"),
        (dict(depth=np.full((9, 8), 2.0)), errors.InvalidFlow, r"depth has shape \(9, 8\)"),
        (dict(depth=-2.0), errors.InvalidInput, "depth must be > 0"),
        (dict(depth=math.inf), errors.InvalidInput, "depth must be a finite"),
        (dict(manning_n=0.0), errors.InvalidInput, "manning_n must be > 0"),
        (dict(manning_n=-0.03), errors.InvalidInput, "manning_n must be > 0"),
        (dict(manning_n=_with(0.0)), errors.InvalidFlow, "manning_n must be a finite number > 0"),
        (dict(manning_n=np.ones((3, 3))), errors.InvalidFlow, "manning_n has shape"),
        (dict(depth=ChannelDepth(2.0, 3.0)), errors.InvalidFlow, r"bank_depth .* at most"),
        (dict(depth=ChannelDepth(2.0, 0.0)), errors.InvalidFlow, "bank_depth must be > 0"),
        (dict(depth=ChannelDepth(np.nan, 1.0)), errors.InvalidFlow, "max_depth must be a fin"),
        (dict(depth=ChannelDepth(-1.0, -2.0)), errors.InvalidFlow, "max_depth must be > 0"),
        (dict(depth=ChannelDepth(2.0, 1.0, -1)), errors.InvalidFlow, "bend_shift must be ≥ 0"),
    ],
)
def test_bad_depth_and_roughness_are_refused_naming_the_field(kwargs, error, words):
    with pytest.raises(error, match=words):
        _bad(**kwargs)


def test_land_values_of_a_depth_field_are_ignored():
    water = np.zeros((9, 9), dtype=bool)
    water[2:7] = True
    depth = np.where(water, 2.0, np.nan)
    a = stream_function_flow(water, 1.0, 1.0, depth, {(0, 0): 0, (8, 0): 1})
    b = stream_function_flow(water, 1.0, 1.0, 2.0, {(0, 0): 0, (8, 0): 1})
    np.testing.assert_array_equal(a.u, b.u)


# -- the mission spec's optional depth_model -----------------------------------------------


@pytest.fixture(scope="module")
def spec():
    return scenario_spec(channel_scenario())


def _with_model(spec, model):
    s = copy.deepcopy(spec)
    for w in s["windows"]:
        w["flow"]["depth_model"] = model
    return s


def test_spec_without_the_key_is_unchanged_and_with_it_changes_flow_and_hash(spec):
    base = build_mission(**spec)
    assert "depth_model" not in spec["windows"][0]["flow"]
    null = build_mission(**_with_model(spec, None))
    np.testing.assert_array_equal(null.windows[0].u, base.windows[0].u)
    model = {"kind": "channel", "bank_depth": 0.5, "bend_shift": 1.0}
    deep = build_mission(**_with_model(spec, model))
    speed = np.hypot(base.windows[0].u, base.windows[0].v)
    water = speed > 0
    deep_speed = np.hypot(deep.windows[0].u, deep.windows[0].v)
    assert np.abs(deep_speed[water] / speed[water] - 1).max() > 0.2
    m, c = spec["mission"], spec["choices"][0]
    plain = inputs_hash(m, c, spec["windows"][0], "fast")
    with_model = inputs_hash(m, c, _with_model(spec, model)["windows"][0], "fast")
    assert plain != with_model
    assert plain == inputs_hash(m, c, copy.deepcopy(spec["windows"][0]), "fast")


@pytest.mark.parametrize(
    ("model", "words"),
    [
        ({"kind": "bathymetry", "bank_depth": 1.0}, "kind one of"),
        ("deep", "must be an object"),
        ({"kind": "channel"}, "needs bank_depth"),
        ({"kind": "channel", "bank_depth": 1.0, "slope": 2}, r"unknown field.*slope"),
        ({"kind": "channel", "bank_depth": 99.0}, r"window 'all-day'.*bank_depth .* at most"),
        ({"kind": "channel", "bank_depth": "1"}, "bank_depth must be a number"),
        ({"kind": "channel", "bank_depth": 1.0, "bend_shift": -2.0}, "bend_shift must be ≥ 0"),
        ({"kind": "channel", "bank_depth": True}, "bank_depth must be a number"),
    ],
)
def test_bad_depth_model_in_a_spec_is_named(spec, model, words):
    with pytest.raises(errors.InvalidFlow, match=words):
        build_mission(**_with_model(spec, model))


# -- measured depth points -------------------------------------------------------------------


def test_depth_points_are_interpolated_and_the_deep_side_is_fast():
    water = np.zeros((30, 60), dtype=bool)
    water[5:25] = True
    rows = np.array([6.0, 6.0, 23.0, 23.0, 14.0])
    cols = np.array([0.0, 59.0, 0.0, 59.0, 30.0])
    depths = np.array([6.0, 6.0, 1.0, 1.0, 3.0])
    field = depth_from_points(water, 2.0, rows, cols, depths)
    assert field[6, 0] == pytest.approx(6.0, rel=1e-9) and field[14, 30] == pytest.approx(3.0)
    assert np.all(np.isnan(field[~water]))
    assert field[water].min() >= 1.0 and field[water].max() <= 6.0
    flow = stream_function_flow(water, 2.0, Q, field, {(0, 0): 0.0, (29, 0): 1.0})
    for col in (0, 30, 59):
        assert float(np.sum(flow.u[5:25, col] * field[5:25, col]) * 2.0) == pytest.approx(Q)
    assert flow.u[6, 30] > 1.15 * flow.u[23, 30]
    assert 5 + np.argmax(flow.u[5:25, 30]) < 15  # fastest in the deep (southern) half


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (([30.0], [4.0], [2.0]), r"depth point 0 at \(row 30.0, col 4.0\) is off the 9 × 9 grid"),
        (([4.0], [-0.6], [2.0]), "is off the"),
        (([4.0, 4.0], [1.0, 2.0], [2.0, np.nan]), "depth point 1: depth must be a finite"),
        (([4.0], [1.0], [-2.0]), "depth point 0: depth must be a finite number > 0"),
        (([], [], []), "at least one"),
        (([1.0, 2.0], [1.0], [2.0, 3.0]), "as many rows, cols and depths"),
    ],
)
def test_bad_depth_points_are_refused(args, words):
    water = np.zeros((9, 9), dtype=bool)
    water[2:7] = True
    with pytest.raises(errors.InvalidFlow, match=words):
        depth_from_points(water, 1.0, *args)


def _points_at(spec, offsets, depths):
    """Depth points at (east, north) metre offsets from the channel scenario's water centre."""
    mission = build_mission(**spec)
    x0, y0 = mission.grid.meshgrid()[0].mean(), mission.grid.meshgrid()[1].mean()
    return [
        {"position": [float(c) for c in mission.grid.to_lonlat(x0 + dx, y0 + dy)], "depth": d}
        for (dx, dy), d in zip(offsets, depths, strict=True)
    ]


def test_spec_depth_points_give_a_faster_deep_side(spec):
    base = build_mission(**spec)
    speed = np.hypot(base.windows[0].u, base.windows[0].v)
    water = speed > 0
    cols = np.flatnonzero(water.any(axis=0))
    west, east = cols[: cols.size // 3], cols[-cols.size // 3 :]
    points = _points_at(spec, [(-100.0, 0.0), (100.0, 0.0)], [8.0, 1.0])
    built = build_mission(**_with_model(spec, {"kind": "points", "points": points}))
    deep = np.hypot(built.windows[0].u, built.windows[0].v)
    assert deep[:, west][water[:, west]].mean() > 1.1 * deep[:, east][water[:, east]].mean()
    assert np.abs(deep[water] / speed[water] - 1).max() > 0.2


@pytest.mark.parametrize(
    ("points", "words"),
    [
        ([{"position": [0.0, 0.0], "depth": 2.0}], r"depth point 0 \(0.0, 0.0\) lies outside"),
        ([], "non-empty list"),
        ("deep", "non-empty list"),
        ([{"position": [0.0], "depth": 2.0}], r"points\[0\]\.position must be \[lon, lat\]"),
        ([{"position": [0.0, 0.0], "depth": 0}], r"points\[0\]\.depth must be a finite"),
        ([{"position": [0.0, 0.0], "depth": True}], r"points\[0\]\.depth must be a finite"),
        ([{"position": [0.0, 0.0], "depth": 1.0}] * 5001, "lists 5,001 points; at most 5,000"),
    ],
)
def test_bad_depth_points_in_a_spec_are_named(spec, points, words):
    with pytest.raises(errors.InvalidFlow, match=words):
        build_mission(**_with_model(spec, {"kind": "points", "points": points}))
