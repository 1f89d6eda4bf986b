"""Synthetic stream-function flow: conservation, banks, split, reversal, an analytic bend."""

import math

import numpy as np
import pytest

from app.core import errors
from app.core.flow import T_M2, TidalDischarge, stream_function_flow, uniform_flow
from app.core.flow.tide import format_epoch, parse_epoch, tidal_phase
from tests.support.flows import branch_rows, fork

DX = 10.0
Q, DEPTH = 300.0, 3.0  # m³/s, m → 100 m²/s per metre of depth


def column_flux(flow, water, col, rows):
    """Discharge per metre of depth (m²/s) east through the water of ``col`` within ``rows``."""
    sel = np.zeros(water.shape[0], dtype=bool)
    sel[rows] = True
    return float(np.sum(flow.u[sel & water[:, col], col]) * flow.dy)


@pytest.fixture(scope="module")
def fork_flow():
    water, banks = fork()
    return water, stream_function_flow(water, DX, Q, DEPTH, banks)


def test_discharge_is_conserved_through_every_cross_section(fork_flow):
    water, flow = fork_flow
    q = Q / DEPTH
    for col in (0, 17, 40, 79, 80, 110, 149):
        assert column_flux(flow, water, col, slice(None)) == pytest.approx(q, rel=0.01)


def test_requested_split_between_the_branches(fork_flow):
    water, flow = fork_flow
    q = Q / DEPTH
    for col in (85, 120, 149):
        south, north = branch_rows(water, col)
        assert column_flux(flow, water, col, south) == pytest.approx(0.8 * q, rel=0.02)
        assert column_flux(flow, water, col, north) == pytest.approx(0.2 * q, rel=0.02)


def test_no_water_crosses_a_bank(fork_flow):
    water, flow = fork_flow
    u_face, v_face = flow.face_velocities()
    mean_speed = np.hypot(flow.u, flow.v)[water].mean()
    land = ~water
    across_x = u_face[:, 1:-1][land[:, :-1] != land[:, 1:]]
    across_y = v_face[1:-1, :][land[:-1, :] != land[1:, :]]
    assert across_x.size > 50 and across_y.size > 50
    assert np.abs(across_x).max() <= 1e-9 * mean_speed
    assert np.abs(across_y).max() <= 1e-9 * mean_speed
    assert not np.any(flow.u[land]) and not np.any(flow.v[land])


def test_face_velocities_are_divergence_free(fork_flow):
    _, flow = fork_flow
    u_face, v_face = flow.face_velocities()
    div = np.diff(u_face, axis=1) / flow.dx + np.diff(v_face, axis=0) / flow.dy
    assert np.abs(div).max() <= 1e-12 * np.abs(u_face).max() / flow.dx


def test_flow_goes_downstream_east(fork_flow):
    water, flow = fork_flow
    assert np.all(flow.u[:, :70][water[:, :70]] > 0)


def test_negative_discharge_reverses_and_zero_stops_the_flow(fork_flow):
    water, flow = fork_flow
    _, banks = fork()
    flood = stream_function_flow(water, DX, -Q, DEPTH, banks)
    np.testing.assert_allclose(flood.u, -flow.u, atol=1e-12)
    np.testing.assert_allclose(flood.v, -flow.v, atol=1e-12)
    still = stream_function_flow(water, DX, 0.0, DEPTH, banks)
    assert not np.any(still.u) and not np.any(still.v) and not np.any(still.psi)


def test_unit_flow_scales_to_any_discharge(fork_flow):
    water, flow = fork_flow
    _, banks = fork()
    unit = stream_function_flow(water, DX, 1.0, DEPTH, banks)
    scaled = unit.scaled(Q)
    np.testing.assert_allclose(scaled.u, flow.u, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(scaled.psi, flow.psi, rtol=1e-9, atol=1e-9)
    with pytest.raises(errors.InvalidFlow, match="finite"):
        unit.scaled(np.nan)


def test_north_flowing_channel_follows_the_sign_convention():
    """Looking downstream (north) the right bank is east: ψ_east = 0, ψ_west = q → v > 0."""
    water = np.zeros((40, 30), dtype=bool)
    water[:, 10:20] = True
    flow = stream_function_flow(water, (2.0, 4.0), 50.0, 5.0, {(0, 29): 0.0, (0, 0): 1.0})
    np.testing.assert_allclose(flow.v[water], 10.0 / (10 * 2.0), rtol=1e-9)
    np.testing.assert_allclose(flow.u[water], 0.0, atol=1e-12)


def test_half_annulus_bend_matches_the_analytic_potential_flow():
    """Flow round a bend between radii r1, r2: ψ = q ln(r/r1)/ln(r2/r1), speed q/(r ln(r2/r1)).

    Far from the edges (where the inflow is uniform, not 1/r) the discrete speed is within a
    few percent of the exact one; the staircase banks cost the most near the bank cells.
    """
    r1, r2, h, q = 40.0, 80.0, 1.0, 10.0
    y, x = (np.mgrid[0:100, 0:200] + 0.5) * h
    x -= 100.0
    r, theta = np.hypot(x, y), np.arctan2(y, x)
    water = (r > r1) & (r < r2)
    flow = stream_function_flow(water, h, q, 1.0, {(0, 100): 0.0, (99, 0): 1.0})
    speed = np.hypot(flow.u, flow.v)
    exact = q / (r * math.log(r2 / r1))
    far = water & (np.abs(theta - np.pi / 2) < 0.5) & (r > r1 + 2 * h) & (r < r2 - 2 * h)
    error = np.abs(speed[far] / exact[far] - 1)
    assert error.mean() < 0.02
    assert error.max() < 0.08
    radial = np.abs(flow.u * np.cos(theta) + flow.v * np.sin(theta)) / np.maximum(speed, 1e-30)
    assert radial[far].mean() < 0.01
    assert radial[far & (r > r1 + 4 * h) & (r < r2 - 4 * h)].max() < 0.05
    top = np.abs(theta - np.pi / 2) < 0.3
    inner = speed[top & (np.abs(r - 45) < 0.5)].mean()
    outer = speed[top & (np.abs(r - 75) < 0.5)].mean()
    assert inner / outer == pytest.approx(75 / 45, rel=0.03)


def test_floating_island_splits_a_symmetric_channel_in_half():
    water = np.zeros((41, 101), dtype=bool)
    water[5:36] = True
    water[17:24, 45:56] = False
    q = 31.0
    flow = stream_function_flow(water, 1.0, q, 1.0, {(0, 0): 0.0, (40, 0): 1.0})
    assert column_flux(flow, water, 50, slice(0, 20)) == pytest.approx(q / 2, rel=1e-9)
    assert column_flux(flow, water, 50, slice(20, None)) == pytest.approx(q / 2, rel=1e-9)
    assert flow.psi[20, 50] == pytest.approx(q / 2, rel=1e-9)
    pinned = stream_function_flow(water, 1.0, q, 1.0, {(0, 0): 0.0, (40, 0): 1.0, (20, 50): 0.3})
    assert column_flux(pinned, water, 50, slice(0, 20)) == pytest.approx(0.3 * q, rel=1e-9)


@pytest.mark.parametrize(
    ("change", "error", "words"),
    [
        (dict(water=np.ones((10, 10), dtype=np.int8)), errors.InvalidArray, "boolean"),
        (dict(water=np.ones(10, dtype=bool)), errors.InvalidArray, "2-D"),
        (dict(water=np.ones((2, 9), dtype=bool)), errors.InvalidArray, "3 × 3"),
        (dict(water=np.zeros((9, 9), dtype=bool)), errors.InvalidArray, "no water"),
        (dict(water=np.ones((9, 9), dtype=bool), banks={}), errors.InvalidFlow, "no land"),
        (dict(banks={(0, 0): 0.0}), errors.InvalidFlow, r"missing the land piece .*row 7"),
        (dict(banks={(0, 0): 0.5, (8, 0): 0.5}), errors.InvalidFlow, "has the fraction 0.5"),
        (
            dict(water=np.pad(np.ones((5, 5), bool), 2), banks={(0, 0): 0}),
            errors.InvalidFlow,
            "no edge",
        ),
        (dict(banks={(0, 0): 0.0, (8, 0): 1.0, (4, 4): 0.5}), errors.InvalidFlow, "is water"),
        (dict(banks={(0, 0): 0.0, (0, 5): 1.0}), errors.InvalidFlow, "same land piece"),
        (dict(banks={(0, 0): 0.0, (9, 0): 1.0}), errors.InvalidFlow, "outside"),
        (dict(banks={(0, 0): 0.0, "top": 1.0}), errors.InvalidFlow, "row, col"),
        (dict(banks={(0, 0): 0.0, (8, 0): math.inf}), errors.InvalidInput, "finite"),
        (dict(discharge=math.nan), errors.InvalidInput, "discharge"),
        (dict(discharge="a lot"), errors.InvalidInput, "discharge"),
        (dict(depth=0.0), errors.InvalidInput, "depth"),
        (dict(spacing=-1.0), errors.InvalidSpacing, "> 0"),
    ],
)
def test_bad_input_is_rejected_with_a_clear_message(change, error, words):
    water = np.zeros((9, 9), dtype=bool)
    water[2:7] = True
    args = dict(water=water, spacing=1.0, discharge=1.0, depth=1.0, banks={(0, 0): 0, (8, 0): 1})
    args.update(change)
    with pytest.raises(error, match=words):
        stream_function_flow(**args)


def test_uniform_flow():
    u, v = uniform_flow((4, 6), 0.5, -0.25)
    assert u.shape == v.shape == (4, 6) and u.dtype == np.float64
    assert np.all(u == 0.5) and np.all(v == -0.25)
    with pytest.raises(errors.InvalidInput, match="finite"):
        uniform_flow((4, 6), np.nan, 0.0)


def test_tidal_discharge_follows_the_m2_cosine():
    assert T_M2 == pytest.approx(12.42 * 3600)
    tide = TidalDischarge(mean=500.0, amplitude=800.0, t0=1000.0)
    assert tide.at(1000.0) == pytest.approx(1300.0)
    assert tide.at(1000.0 + T_M2 / 2) == pytest.approx(-300.0)  # flood reverses the river
    assert tide.at(1000.0 + T_M2 / 4) == pytest.approx(500.0)
    assert tide.at(1000.0 + 3 * T_M2 + 123.0) == pytest.approx(tide.at(1123.0))
    assert tide.at_phase(180.0) == pytest.approx(tide.at(1000.0 + T_M2 / 2))  # degrees
    assert tide.at_phase(90.0) == pytest.approx(tide.at(1000.0 + T_M2 / 4))
    assert tide.at_phase(0.0) == 1300.0
    t = np.linspace(5000.0, 9000.0, 40001)
    values = np.array([tide.at(s) for s in t])
    quadrature = float(np.sum(0.5 * (values[1:] + values[:-1]) * np.diff(t))) / 4000.0
    assert tide.window_mean(5000.0, 9000.0) == pytest.approx(quadrature, rel=1e-8)
    assert tide.window_mean(0.0, T_M2) == pytest.approx(500.0)


def test_tidal_phase_of_a_unix_time_from_the_epoch():
    epoch = parse_epoch("2026-12-01T00:00:00Z")
    assert epoch == 1796083200.0
    assert parse_epoch("2026-12-01T01:00:00+01:00") == epoch
    assert format_epoch(epoch) == "2026-12-01T00:00:00Z"
    assert tidal_phase(epoch, epoch) == 0.0
    assert tidal_phase(epoch + T_M2 / 4, epoch) == pytest.approx(90.0)
    assert tidal_phase(epoch - T_M2 / 4, epoch) == pytest.approx(270.0)
    assert tidal_phase(epoch + 7 * T_M2 + T_M2 / 2, epoch) == pytest.approx(180.0)
    assert 0.0 <= tidal_phase(epoch - 1e-9, epoch) < 360.0
    assert tidal_phase(T_M2 / 8) == pytest.approx(45.0)  # default epoch: the UNIX epoch
    for bad, message in (
        ("2026-12-01T00:00:00", "no UTC offset"),
        ("noon", "ISO-8601"),
        (12.0, "ISO-8601"),
    ):
        with pytest.raises(errors.InvalidInput, match=message):
            parse_epoch(bad)
    with pytest.raises(errors.InvalidInput, match="unix_time"):
        tidal_phase(float("nan"))


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        (dict(mean=math.nan, amplitude=1.0), "mean"),
        (dict(mean=1.0, amplitude=-1.0), "amplitude"),
        (dict(mean=1.0, amplitude=1.0, period=0.0), "period"),
        (dict(mean="high", amplitude=1.0), "mean"),
    ],
)
def test_tidal_discharge_rejects_bad_parameters(kwargs, words):
    with pytest.raises(errors.InvalidInput, match=words):
        TidalDischarge(**kwargs)


def test_tidal_window_must_have_positive_length():
    with pytest.raises(errors.InvalidInput, match="end after"):
        TidalDischarge(1.0, 1.0).window_mean(10.0, 10.0)
