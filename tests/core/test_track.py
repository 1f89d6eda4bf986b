"""Derived telemetry (issue 5, item 4): mode segments, drift-only velocities, exports, events.

Velocities are checked against analytic drifts (uniform currents, exact to float precision),
true-axis components against geodesic tracks from pyproj.Geod, and noise against the
estimator's analytic variance. Events run on the straight test channel, whose regions are
known: at y = 700 m, L is |x| ≤ ~12.8 m, D is ~17.4 m ≤ |x|, T_shore is |x| ≥ 54 m (the 4 m
cells make positions with |x| ≥ 52 m unsafe), all relative to ``missions.ORIGIN``.
"""

import dataclasses
import io
import itertools
import json
import math
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pyproj
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import box

from app.core.errors import InvalidInput
from app.core.fixes import Fix
from app.core.flow import T_M2
from app.core.grid import lonlat_to_xy, xy_to_lonlat
from app.core.onboard import OnboardPolicy, Validity
from app.core.policy import build_policy
from app.core.policyfile import encode
from app.core.track import (
    CSV_COLUMNS,
    EVENT_KINDS,
    MAX_DRIFTER_ID,
    DriftVelocities,
    Event,
    actuated_fraction,
    canonical_fixes,
    detect_events,
    drift_velocities,
    fix_key,
    mode_segments,
    replay_events,
    trajectory_netcdf,
    velocities_csv,
    velocities_geojson,
)
from tests.support.missions import ORIGIN

EPSG = 32610
T0 = datetime(2026, 5, 1, 10, 0, tzinfo=UTC)
CURRENT = (0.3, -0.6)  # m/s, east and north


def at(seconds):
    return T0 + timedelta(seconds=seconds)


def fix_xy(x, y, seconds, mode="drift", **kw):
    """A fix at local channel coordinates (m from ``ORIGIN``, UTM 10N)."""
    lon, lat = xy_to_lonlat(np.array(ORIGIN[0] + x), np.array(ORIGIN[1] + y), EPSG)
    return Fix(t=at(seconds), lat=float(lat), lon=float(lon), mode=mode, **kw)


def uniform_track(modes, times, current=CURRENT, thrust=(0.0, 0.0)):
    """Fixes of a drifter carried by ``current`` (plus ``thrust`` while actuating)."""
    fixes, x, y = [], 0.0, 500.0
    for k, (mode, t) in enumerate(zip(modes, times, strict=True)):
        if k:
            dt = t - times[k - 1]
            push = thrust if modes[k - 1] == "actuate" else (0.0, 0.0)
            x += (current[0] + push[0]) * dt
            y += (current[1] + push[1]) * dt
        fixes.append(fix_xy(x, y, t, mode, seq=k))
    return fixes


def local_xy(lon, lat):
    x, y = lonlat_to_xy(np.asarray(lon), np.asarray(lat), EPSG)
    return x - ORIGIN[0], y - ORIGIN[1]


# Canonical order -----------------------------------------------------------------------------


def test_canonical_order_sorts_by_time_then_seq_and_drops_repeats():
    a = fix_xy(0, 0, 4, seq=2)
    b = fix_xy(0, 0, 4, seq=1)
    c = fix_xy(0, 0, 2)
    d = fix_xy(0, 0, 4)  # no seq: before any seq at the same time
    assert canonical_fixes([a, b, a, c, d, b]) == [c, d, b, a]


def test_conflicting_repeats_keep_the_same_fix_whatever_the_order():
    one = fix_xy(0, 0, 0, seq=5)
    other = dataclasses.replace(one, lat=one.lat + 1e-5, battery_v=3.9)
    assert canonical_fixes([one, other]) == canonical_fixes([other, one]) == [one]


def test_times_are_normalised_to_utc():
    local = timezone(timedelta(hours=-7))
    fix = fix_xy(0, 0, 0)
    (out,) = canonical_fixes([dataclasses.replace(fix, t=fix.t.astimezone(local))])
    assert out.t == fix.t and out.t.utcoffset() == timedelta(0)


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("2026-05-01,38.2,-121.5,drift", "is a str, not a Fix"),
        (None, "is a NoneType, not a Fix"),
        (Fix(datetime(2026, 5, 1), 38.2, -121.5, "drift"), "timezone-aware"),
        (Fix(at(0), math.nan, -121.5, "drift"), "lat must be finite"),
        (Fix(at(0), 38.2, 181.0, "drift"), "outside"),
        (Fix(at(0), 38.2, -121.5, "'; DROP TABLE fixes;--"), "mode must be one of"),
        (Fix(at(0), 38.2, -121.5, "\u202e" * 10**6), "mode must be one of"),
        (Fix(at(0), 38.2, -121.5, "drift", seq=-1), "seq must be"),
        (Fix(datetime(1970, 1, 1, tzinfo=UTC), 38.2, -121.5, "drift"), "before 2010"),
    ],
)
def test_unusable_fixes_are_refused_by_position(item, message):
    with pytest.raises(InvalidInput, match=message) as info:
        canonical_fixes([fix_xy(0, 0, 0), item])
    assert "fixes[1]" in str(info.value) and len(str(info.value)) < 200


# Segments and actuated time -----------------------------------------------------------------


def test_mode_segments_are_maximal_runs_in_time_order():
    modes = ["drift", "drift", "actuate", "actuate", "drift", "actuate"]
    times = [0, 2, 4, 10, 12, 20]
    fixes = [fix_xy(0, 0, t, m) for m, t in zip(modes, times, strict=True)]
    segments = mode_segments(reversed(fixes))
    assert [(s.mode, s.first_index, s.last_index) for s in segments] == [
        ("drift", 0, 1),
        ("actuate", 2, 3),
        ("drift", 4, 4),
        ("actuate", 5, 5),
    ]
    assert [(s.start, s.end) for s in segments] == [
        (at(0), at(2)),
        (at(4), at(10)),
        (at(12), at(12)),
        (at(20), at(20)),
    ]
    assert segments[1].fixes == tuple(fixes[2:4])
    assert mode_segments([]) == []


def test_actuated_fraction_gives_each_interval_the_earlier_fixs_mode():
    modes = ["drift", "drift", "actuate", "actuate", "drift", "actuate"]
    times = [0, 2, 4, 10, 12, 20]
    fixes = [fix_xy(0, 0, t, m) for m, t in zip(modes, times, strict=True)]
    # Actuated intervals: 4→10 and 10→12 (the last fix's mode covers no interval).
    assert actuated_fraction(fixes) == pytest.approx(8 / 20, abs=1e-15)
    assert actuated_fraction(fixes[:1]) == 0.0
    assert actuated_fraction([]) == 0.0
    same_time = [fix_xy(0, 0, 0, "actuate", seq=1), fix_xy(0, 0, 0, "actuate", seq=2)]
    assert actuated_fraction(same_time) == 0.0


# Drift velocities: analytic drifts --------------------------------------------------------


def test_uniform_current_is_recovered_exactly_with_irregular_sampling():
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(1.0, 3.0, 60)).round(6).tolist()
    fixes = uniform_track(["drift"] * 60, times)
    v = drift_velocities(fixes)
    assert v.epsg == EPSG and len(v) == 58
    np.testing.assert_allclose(v.u, CURRENT[0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(v.v, CURRENT[1], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(v.fix_index, np.arange(1, 59))
    np.testing.assert_array_equal(v.segment, 0)
    # Time and place: the midpoint of the two smoothed positions, (p_k + 2 p_k+1 + p_k+2) / 4.
    t = np.array(times)
    t_mid = (t[:-2] + 2 * t[1:-1] + t[2:]) / 4
    got = (v.t - np.datetime64(T0.replace(tzinfo=None), "us")) / np.timedelta64(1, "s")
    np.testing.assert_allclose(got, t_mid, rtol=0, atol=1e-6)
    x, y = local_xy(v.lon, v.lat)
    np.testing.assert_allclose(x, CURRENT[0] * (t_mid - t[0]), rtol=0, atol=1e-6)
    np.testing.assert_allclose(y, 500.0 + CURRENT[1] * (t_mid - t[0]), rtol=0, atol=1e-6)


def test_no_estimate_uses_an_actuated_fix_or_its_neighbour():
    modes = ["drift"] * 10 + ["actuate"] * 4 + ["drift"] * 3 + ["actuate"] + ["drift"] * 4
    modes += ["actuate"] * 2 + ["drift"] * 8
    # Thrust while actuating moves the drifter at 1.3 m/s more: any estimate touching an
    # actuated interval would be off by ≥ 0.3 m/s.
    fixes = uniform_track(modes, [2.0 * k for k in range(len(modes))], thrust=(1.0, 0.8))
    v = drift_velocities(fixes)
    np.testing.assert_allclose(v.u, CURRENT[0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(v.v, CURRENT[1], rtol=0, atol=1e-8)
    for c in v.fix_index:
        window = modes[max(c - 2, 0) : c + 3]  # the three fixes used and their neighbours
        assert set(window) == {"drift"}, c
    # Runs of 10, 3, 4, 8 drift fixes lose the fixes next to actuation: 9, 1, 2, 7 usable.
    assert len(v) == (9 - 2) + (7 - 2)
    np.testing.assert_array_equal(np.unique(v.segment), [0, 1])


def test_gaps_longer_than_max_gap_split_runs():
    times = [2.0 * k for k in range(10)] + [18.0 + 121.0 + 2.0 * k for k in range(10)]
    fixes = uniform_track(["drift"] * 20, times)
    split = drift_velocities(fixes)
    assert len(split) == 16 and np.array_equal(np.unique(split.segment), [0, 1])
    assert 9 not in split.fix_index and 10 not in split.fix_index
    joined = drift_velocities(fixes, max_gap_s=121.0)
    assert len(joined) == 18 and set(joined.segment) == {0}
    np.testing.assert_allclose(joined.u, CURRENT[0], rtol=0, atol=1e-8)


def test_short_or_actuated_tracks_give_no_estimates():
    assert len(drift_velocities([])) == 0
    assert drift_velocities([]).epsg is None
    two = uniform_track(["drift"] * 2, [0.0, 2.0])
    assert len(drift_velocities(two)) == 0
    acting = uniform_track(["actuate"] * 10, [2.0 * k for k in range(10)])
    empty = drift_velocities(acting)
    assert len(empty) == 0 and empty.epsg == EPSG
    assert empty.u.dtype == np.float64 and empty.t.dtype == np.dtype("datetime64[us]")


def test_three_fixes_at_one_time_give_no_estimate_rather_than_infinity():
    fixes = [fix_xy(0, 0, 0, seq=k) for k in range(3)] + [fix_xy(1, 0, 2, seq=3)]
    v = drift_velocities(fixes)
    assert np.all(np.isfinite(v.u)) and list(v.fix_index) == [2]


def test_gaussian_position_noise_averages_out_within_its_analytic_error():
    sigma, dt, n = 2.5, 2.0, 3000
    rng = np.random.default_rng(11)
    t = dt * np.arange(n)
    x = ORIGIN[0] + CURRENT[0] * t + rng.normal(0, sigma, n)
    y = ORIGIN[1] + 500 + CURRENT[1] * t + rng.normal(0, sigma, n)
    lon, lat = xy_to_lonlat(x, y, EPSG)
    fixes = [
        Fix(at(float(s)), float(b), float(a), "drift") for s, a, b in zip(t, lon, lat, strict=True)
    ]
    v = drift_velocities(fixes)
    m = n - 2
    # Σ (p_k+2 − p_k) / 2dt telescopes to four fixes: the mean's error is σ / (dt·m).
    tolerance = 5 * sigma / (dt * m)
    assert abs(v.u.mean() - CURRENT[0]) < tolerance
    assert abs(v.v.mean() - CURRENT[1]) < tolerance
    # One estimate's error is σ / (√2·dt), half that of a raw two-fix difference.
    expected = sigma / (math.sqrt(2) * dt)
    assert np.std(v.u) == pytest.approx(expected, rel=0.1)
    assert np.std(v.v) == pytest.approx(expected, rel=0.1)


@pytest.mark.parametrize("lon0", [-121.52, -125.9])  # near and far from 10N's central meridian
def test_true_components_match_a_geodesic_drift(lon0):
    east, north = 0.3, -0.6  # true m/s
    speed = math.hypot(east, north)
    azimuth = math.degrees(math.atan2(east, north))
    times = [2.0 * k for k in range(30)]
    lon, lat, _ = pyproj.Geod(ellps="WGS84").fwd(
        [lon0] * 30, [38.24] * 30, [azimuth] * 30, [speed * t for t in times]
    )
    fixes = [Fix(at(t), b, a, "drift") for t, a, b in zip(times, lon, lat, strict=True)]
    v = drift_velocities(fixes, epsg=EPSG)
    np.testing.assert_allclose(v.u_true, east, rtol=0, atol=1e-5)
    np.testing.assert_allclose(v.v_true, north, rtol=0, atol=1e-5)
    # Grid axes are rotated by the meridian convergence (0.9° and −2.2° here).
    assert np.abs(v.u - v.u_true).min() > 4e-3


def test_the_zone_can_be_chosen_and_is_checked():
    fixes = uniform_track(["drift"] * 10, [2.0 * k for k in range(10)])
    own = drift_velocities(fixes)
    next_zone = drift_velocities(fixes, epsg=32611)
    assert next_zone.epsg == 32611
    np.testing.assert_allclose(next_zone.u_true, own.u_true, rtol=0, atol=1e-5)
    assert np.abs(next_zone.u - own.u).min() > 0.03  # 4.5° from that zone's meridian
    for bad in (4326, 3857, True, "32610", 32600):
        with pytest.raises(InvalidInput, match="UTM"):
            drift_velocities(fixes, epsg=bad)


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, "120", True, None])
def test_max_gap_must_be_a_positive_number_of_seconds(bad):
    with pytest.raises(InvalidInput, match="max_gap_s"):
        drift_velocities([], max_gap_s=bad)


def test_velocity_arrays_are_read_only():
    v = drift_velocities(uniform_track(["drift"] * 5, [0.0, 2.0, 4.0, 6.0, 8.0]))
    with pytest.raises(ValueError, match="read-only"):
        v.u[0] = 0.0


# Exports ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mixed():
    modes = ["drift"] * 8 + ["actuate"] * 3 + ["drift"] * 7
    fixes = uniform_track(modes, [2.0 * k for k in range(len(modes))], thrust=(0.5, 0.5))
    return fixes, drift_velocities(fixes)


def test_csv_round_trips_every_value(mixed):
    _fixes, v = mixed
    lines = velocities_csv(v).split("\n")
    assert lines[0] == ",".join(CSV_COLUMNS) and lines[-1] == ""
    rows = [line.split(",") for line in lines[1:-1]]
    assert len(rows) == len(v)
    for k, row in enumerate(rows):
        assert datetime.fromisoformat(row[0]) == v.t[k].astype(datetime).replace(tzinfo=UTC)
        assert row[0].endswith("+00:00")
        floats = [float(c) for c in row[1:7]]
        assert floats == [v.lat[k], v.lon[k], v.u[k], v.v[k], v.u_true[k], v.v_true[k]]
        assert (int(row[7]), int(row[8])) == (v.segment[k], v.fix_index[k])
    assert velocities_csv(drift_velocities([])) == ",".join(CSV_COLUMNS) + "\n"


def test_geojson_points_carry_time_and_velocity(mixed):
    _fixes, v = mixed
    doc = json.loads(json.dumps(velocities_geojson(v), allow_nan=False))
    assert doc["type"] == "FeatureCollection" and doc["utm_epsg"] == EPSG
    assert len(doc["features"]) == len(v)
    first = doc["features"][0]
    assert first["geometry"] == {"type": "Point", "coordinates": [v.lon[0], v.lat[0]]}
    props = first["properties"]
    assert props["u"] == v.u[0] and props["v"] == v.v[0] and props["u_true"] == v.u_true[0]
    assert datetime.fromisoformat(props["time"]).tzinfo is not None
    assert set(props) == {"time", "u", "v", "u_true", "v_true", "segment", "fix_index"}


def test_exports_refuse_other_types():
    for export in (velocities_csv, velocities_geojson):
        with pytest.raises(InvalidInput, match="DriftVelocities"):
            export({"u": [1.0]})


def test_netcdf_is_a_cf_trajectory_with_drift_only_velocities(mixed):
    fixes, v = mixed
    data = trajectory_netcdf("drifter-ä7", fixes, v)
    ds = xr.open_dataset(io.BytesIO(data), engine="scipy")
    raw = xr.open_dataset(io.BytesIO(data), engine="scipy", decode_cf=False)
    assert ds.attrs["Conventions"] == "CF-1.6" and ds.attrs["featureType"] == "trajectory"
    assert ds["trajectory"].item() == "drifter-ä7"
    assert ds["trajectory"].attrs["cf_role"] == "trajectory_id"
    assert dict(ds.sizes) == {"obs": len(fixes)}
    assert raw["time"].attrs["units"] == "seconds since 1970-01-01T00:00:00Z"
    assert ds["time"].attrs["standard_name"] == "time"
    expected_t = np.array([f.t.replace(tzinfo=None) for f in fixes], dtype="datetime64[ns]")
    assert np.abs(ds["time"].values - expected_t).max() <= np.timedelta64(2, "us")
    for name, standard, units, values in (
        ("lat", "latitude", "degrees_north", [f.lat for f in fixes]),
        ("lon", "longitude", "degrees_east", [f.lon for f in fixes]),
    ):
        assert ds[name].attrs["standard_name"] == standard
        assert ds[name].attrs["units"] == units
        np.testing.assert_array_equal(ds[name].values, values)
    east = ds["eastward_sea_water_velocity"]
    north = ds["northward_sea_water_velocity"]
    assert east.attrs["units"] == north.attrs["units"] == "m s-1"
    assert east.attrs["standard_name"] == "eastward_sea_water_velocity"
    assert north.attrs["standard_name"] == "northward_sea_water_velocity"
    assert set(east.encoding["coordinates"].split()) == {"time", "lat", "lon"}
    has = ~np.isnan(east.values)
    assert np.flatnonzero(has).tolist() == v.fix_index.tolist()
    np.testing.assert_array_equal(east.values[has], v.u_true)
    np.testing.assert_array_equal(north.values[has], v.v_true)
    mode = ds["mode"]
    assert mode.attrs["flag_meanings"] == "drift actuate"
    assert mode.attrs["flag_values"].tolist() == [0, 1]
    assert mode.values.tolist() == [int(f.mode == "actuate") for f in fixes]


def test_netcdf_computes_velocities_when_omitted_and_is_deterministic(mixed):
    fixes, v = mixed
    data = trajectory_netcdf("d1", fixes, v)
    assert trajectory_netcdf("d1", list(reversed(fixes)) + fixes[:3]) == data


def test_netcdf_refuses_velocities_of_other_fixes(mixed):
    fixes, v = mixed
    with pytest.raises(InvalidInput, match="not estimated from these fixes"):
        trajectory_netcdf("d1", fixes[:5], v)
    shifted = [dataclasses.replace(f, t=f.t + timedelta(hours=1)) for f in fixes]
    with pytest.raises(InvalidInput, match="not estimated from these fixes"):
        trajectory_netcdf("d1", shifted, v)


@pytest.mark.parametrize("bad", ["", "x" * (MAX_DRIFTER_ID + 1), "a\nb", "a\x00b", 7, None])
def test_netcdf_refuses_bad_drifter_ids(mixed, bad):
    with pytest.raises(InvalidInput, match="drifter_id"):
        trajectory_netcdf(bad, mixed[0])


def test_netcdf_needs_a_fix():
    with pytest.raises(InvalidInput, match="at least one fix"):
        trajectory_netcdf("d1", [])


# Events on the test channel ------------------------------------------------------------------


@pytest.fixture(scope="module")
def built(channel):
    return build_policy(channel, channel.windows[0], channel.path_choices["only"], created=T0)


@pytest.fixture(scope="module")
def policy(built):
    return OnboardPolicy.decode(built.encode())


@pytest.fixture(scope="module")
def am_pm(built):
    """The same arrays as two windows: 00–12 UTC ("am") and 12–24 UTC ("pm")."""
    out = []
    for window, start, end in (("am", 0.0, 43200.0), ("pm", 43200.0, 0.0)):
        meta = dataclasses.replace(
            built.data.meta, window=window, validity=Validity("time_of_day", start, end)
        )
        out.append(OnboardPolicy.decode(encode(dataclasses.replace(built.data, meta=meta))))
    return out


def track(xs, modes, start=0.0, shas=None):
    """Fixes every 2 s drifting south at 1.2 m a fix, at the given x (m across the channel)."""
    shas = shas or [None] * len(xs)
    return [
        fix_xy(x, 700.0 - 1.2 * k, start + 2.0 * k, mode, seq=k, policy_sha=sha)
        for k, (x, mode, sha) in enumerate(zip(xs, modes, shas, strict=True))
    ]


def modes_of(code):
    return ["actuate" if c == "a" else "drift" for c in code]


RESCUE = track([0, 0, 16, 36, 36, 30, 15, 4, 0, 0], modes_of("dddaaaaddd"))
BEACHING = track([0, 0, 30, 44, 50, 56, 58, 50, 56], modes_of("dddaaaaaa"))
IGNORING = track([0, 0, 30, 36, 40, 40, 40, 0, 0, 0, 0, 0], modes_of("dddddddddaad"))
LATER = at(60)  # the event tracks last under 30 s


def summary(events):
    return [(e.kind, e.fix_index) for e in events]


def test_regions_are_where_the_docstring_says(policy):
    def region(x):
        X, Y = ORIGIN[0] + x, ORIGIN[1] + 700.0
        return policy.in_target(X, Y), policy.in_danger(X, Y), policy.safe_at(X, Y)

    # Exact V_shore = (54 − |x|)/0.1 s is 300 s at 24 m. The margin (policy.SHORE_MARGIN) takes
    # the value one cell (4 m) nearer the bank, less 1 % and four cells at 0.7 m/s: 300 s where
    # 0.99 · (50 − |x|)/0.1 − 4 · 4/0.7 = 300, at |x| = 17.4 m.
    assert region(12.0) == (True, False, True)
    assert region(16.0) == (False, False, True)
    assert region(16.8) == (False, False, True)
    assert region(18.0) == (False, True, True)
    assert region(20.0) == (False, True, True)
    assert region(26.0) == (False, True, True)
    assert region(50.0) == (False, True, True)
    assert region(52.0) == (False, True, False)


def test_drifting_into_danger_then_actuating_back_to_the_centre(policy):
    events = detect_events(RESCUE, policies=[policy], now=LATER)
    assert summary(events) == [("danger", 3), ("target", 7)]
    danger = events[0]
    assert danger.t == RESCUE[3].t and danger.seq == 3
    assert danger.detail == {
        "lon": RESCUE[3].lon,
        "lat": RESCUE[3].lat,
        "window": "all-day",
        "outside_grid": False,
    }
    assert danger.key == ("danger", RESCUE[3].t, 3)


def test_a_track_into_the_bank_is_beached_once_per_entry(policy):
    events = detect_events(BEACHING, policies=[policy], now=LATER)
    assert summary(events) == [("danger", 2), ("beached", 5), ("beached", 8)]


def test_a_lone_fix_ashore_between_fixes_afloat_is_gps_scatter_not_a_beaching(policy):
    # 56 m is ashore (as in BEACHING), 50 m afloat: one fix over the bank line, then back.
    grazing = track([0, 30, 44, 50, 56, 50, 44], modes_of("ddaaaaa"))
    assert "beached" not in [
        kind for kind, _ in summary(detect_events(grazing, policies=[policy], now=LATER))
    ]
    # The newest fix ashore counts until the next one says otherwise.
    assert ("beached", 4) in summary(detect_events(grazing[:5], policies=[policy], now=LATER))
    # Two fixes ashore in a row: beached at the first.
    ashore = track([0, 30, 44, 50, 56, 58, 50], modes_of("ddaaaaa"))
    assert ("beached", 4) in summary(detect_events(ashore, policies=[policy], now=LATER))


def test_drifting_on_inside_danger_is_a_mode_disagreement(policy):
    events = detect_events(IGNORING, policies=[policy], now=LATER)
    assert summary(events) == [
        ("danger", 2),
        ("mode_disagreement", 3),  # smoothed (30 + 36) / 2 = 33 m is in D
        ("target", 7),
        ("mode_disagreement", 9),  # actuating in L: the reference drifts; no new target
    ]
    assert events[1].detail["expected"] == "actuate" and events[1].detail["reported"] == "drift"
    assert events[3].detail["expected"] == "drift" and events[3].detail["reported"] == "actuate"
    raw = detect_events(IGNORING, policies=[policy], now=LATER, smooth=False)
    assert summary(raw)[:2] == [("danger", 2), ("mode_disagreement", 2)]


def test_a_consistent_track_raises_no_mode_disagreement(policy):
    for fixes in (RESCUE, BEACHING):
        kinds = {e.kind for e in detect_events(fixes, policies=[policy], now=LATER)}
        assert "mode_disagreement" not in kinds


def test_leaving_the_grid_is_danger_not_beaching(policy):
    # Off the grid the fix is lost: the drifter, drifting at its last valid fix, drifts on.
    fixes = track([0, 0, 400, 400], modes_of("dddd"))
    events = detect_events(fixes, policies=[policy], now=LATER)
    assert summary(events) == [("danger", 2)]
    assert events[0].detail["outside_grid"] is True


def test_the_reference_holds_the_bearing_for_30_s_after_the_last_valid_fix(policy):
    """Actuating at fix 3 (t = 6 s, smoothed 33 m is in D), then off the grid: the firmware
    holds its heading through t = 36 s and drifts from fix 19 (t = 38 s) on, also when the
    replay resumes part-way through the hold."""
    xs = [0, 0, 30, 36] + [400] * 18
    holding = track(xs, modes_of("ddda" + "a" * 15 + "ddd"))
    assert summary(detect_events(holding, policies=[policy], now=LATER)) == [("danger", 2)]
    forever = track(xs, modes_of("ddda" + "a" * 18))
    events = detect_events(forever, policies=[policy], now=LATER)
    assert summary(events) == [("danger", 2), ("mode_disagreement", 19)]
    assert events[1].detail["expected"] == "drift"
    whole = replay_events(holding, policies=[policy], now=at(3600)).events
    for cut in range(2, len(holding)):
        assert _stored_after([holding[:cut], holding[cut:]], policy) == (whole, 1)


def test_wrong_branch_once_per_entry(policy):
    corners = np.array([[-60.0, 0.0], [-25.0, 1000.0]]) + ORIGIN
    lon, lat = xy_to_lonlat(corners[:, 0], corners[:, 1], EPSG)
    west = box(lon[0], lat[0], lon[1], lat[1])
    fixes = track([0, -30, -30, 0, -30], modes_of("ddddd"))
    events = detect_events(fixes, policies=[policy], wrong_branch=west, now=LATER)
    assert [e.fix_index for e in events if e.kind == "wrong_branch"] == [1, 4]
    elsewhere = detect_events(fixes, policies=[policy], wrong_branch=box(0, 0, 1, 1), now=LATER)
    assert "wrong_branch" not in {e.kind for e in elsewhere}
    with pytest.raises(InvalidInput, match="wrong_branch"):
        detect_events(fixes, policies=[policy], wrong_branch={"type": "Polygon"}, now=LATER)


def test_policy_mismatch_once_per_run(policy):
    good, bad = policy.id[:8], "deadbeef"
    shas = [good, good, None, bad, bad, policy.id, bad, None, bad, good]
    fixes = track([0, 0, 16, 36, 36, 30, 15, 4, 0, 0], modes_of("dddaaaaddd"), shas=shas)
    events = detect_events(fixes, policies=[policy], now=LATER)
    assert summary(events) == [
        ("danger", 3),
        ("policy_mismatch", 3),
        ("policy_mismatch", 6),  # a matching fix (5) ended the first run; 7 has no hash
        ("target", 7),
    ]
    assert events[1].detail == {
        "lon": fixes[3].lon,
        "lat": fixes[3].lat,
        "window": "all-day",
        "reported": bad,
        "served": policy.id,
    }


def test_served_hashes_by_window_mapping_or_callable(policy):
    other = "ab" * 32
    fixes = track([0, 0, 0], modes_of("ddd"), shas=[policy.id[:12]] * 3)
    kinds = summary(
        detect_events(fixes, policies=[policy], served_sha={"all-day": other}, now=LATER)
    )
    assert kinds == [("policy_mismatch", 0)]
    upper = {"all-day": policy.id.upper()}
    assert detect_events(fixes, policies=[policy], served_sha=upper, now=LATER) == []
    calls = []

    def served(window):
        calls.append(window)
        return None

    assert detect_events(fixes, policies=[policy], served_sha=served, now=LATER) == []
    assert calls == ["all-day"]  # looked up once per window
    for bad, message in (
        ({"ebb": other}, r"no hash for window\(s\) \['all-day'\]"),
        ({"all-day": "abc"}, "64 hex digits"),
        ({"all-day": None}, "64 hex digits"),
        (lambda w: 42, "64 hex digits"),
        ("ab" * 32, "mapping or a callable"),
    ):
        with pytest.raises(InvalidInput, match=message):
            detect_events(fixes, policies=[policy], served_sha=bad, now=LATER)


def test_the_policy_in_force_follows_the_time_of_day(am_pm):
    am, pm = am_pm
    assert am.id != pm.id
    noon = (datetime(2026, 5, 1, 12, tzinfo=UTC) - T0).total_seconds()
    fixes = track([0] * 5, modes_of("ddddd"), start=noon - 4, shas=[am.id[:8]] * 5)
    events = detect_events(fixes, policies=[pm, am], now=fixes[-1].t)
    assert summary(events) == [("policy_mismatch", 2)]
    assert events[0].t == datetime(2026, 5, 1, 12, tzinfo=UTC)
    assert events[0].detail["window"] == "pm" and events[0].detail["served"] == pm.id


def test_stale_when_the_newest_fix_is_too_old(policy):
    last = RESCUE[-1].t
    assert "stale" not in {
        e.kind for e in detect_events(RESCUE, policies=[policy], now=last + timedelta(seconds=600))
    }
    events = detect_events(RESCUE, policies=[policy], now=last + timedelta(seconds=600.5))
    assert summary(events)[-1] == ("stale", 9)
    assert events[-1].detail["age_s"] == 600.5 and events[-1].key == ("stale", last, 9)
    soon = last + timedelta(seconds=61)
    short = detect_events(RESCUE, policies=[policy], now=soon, stale_after_s=60)
    assert summary(short)[-1] == ("stale", 9)
    assert detect_events([], policies=[policy], now=last) == []


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"policies": []}, "policies is empty"),
        ({"policies": None}, "list of OnboardPolicy"),
        ({"policies": ["policy bytes"]}, r"policies\[0\] is a str"),
        ({"now": datetime(2026, 5, 1)}, "timezone-aware"),
        ({"now": "2026-05-01T10:00Z"}, "timezone-aware"),
        ({"stale_after_s": 0}, "stale_after_s"),
        ({"stale_after_s": math.nan}, "stale_after_s"),
        ({"stale_after_s": "600"}, "stale_after_s"),
    ],
)
def test_bad_event_arguments_are_refused(policy, kwargs, message):
    args = {"policies": [policy], "now": LATER, **kwargs}
    with pytest.raises(InvalidInput, match=message):
        detect_events(RESCUE, **args)


def _tidal(built, window, start, end):
    meta = dataclasses.replace(
        built.data.meta, window=window, validity=Validity("tidal_phase", start, end)
    )
    return OnboardPolicy.decode(encode(dataclasses.replace(built.data, meta=meta)))


def test_the_policy_in_force_follows_the_tidal_phase_from_the_epoch(built):
    """Tidal-phase policies are chosen by the phase of each fix's UTC time from the mission's
    epoch (phase 0°): with phase 180° at noon, the 180°–0° policy is in force from noon on."""
    rising, falling = _tidal(built, "rising", 0.0, 180.0), _tidal(built, "falling", 180.0, 0.0)
    noon_unix = datetime(2026, 5, 1, 12, tzinfo=UTC).timestamp()
    epoch = noon_unix - T_M2 / 2
    noon = (datetime(2026, 5, 1, 12, tzinfo=UTC) - T0).total_seconds()
    fixes = track([0] * 5, modes_of("ddddd"), start=noon - 4, shas=[rising.id[:8]] * 5)
    events = detect_events(fixes, policies=[falling, rising], now=fixes[-1].t, tidal_epoch=epoch)
    assert summary(events) == [("policy_mismatch", 2)]
    assert events[0].detail["window"] == "falling" and events[0].detail["served"] == falling.id
    # With phase 0° 100 s before noon, every fix is in the 0°–180° half: nothing to report.
    later = detect_events(
        fixes, policies=[falling, rising], now=fixes[-1].t, tidal_epoch=noon_unix - 100.0
    )
    assert summary(later) == []


def test_policies_of_mixed_validity_kinds_are_refused(built, am_pm):
    with pytest.raises(InvalidInput, match="one kind"):
        detect_events(RESCUE, policies=[am_pm[0], _tidal(built, "t", 0.0, 0.0)], now=LATER)


def test_events_are_hashable_by_key():
    a = Event("danger", at(0), 3, {"lon": 1.0}, seq=3)
    b = Event("danger", at(0), 5, {"lon": 1.0}, seq=3)
    assert a.key == b.key and hash(a) == hash(b) and a != b
    assert set(EVENT_KINDS) >= {"danger", "target", "beached", "stale", "mode_disagreement"}


# Order independence ------------------------------------------------------------------------


def _base_set():
    """A track with every feature: gap, actuation, beaching, hashes, a conflicting repeat."""
    shas = [None, "deadbeef", None, None, None, None, None, None, None, None]
    first = track([0, 0, 16, 36, 36, 30, 15, 4, 0, 0], modes_of("dddaaaaddd"), shas=shas)
    second = track([0, 0, 30, 44, 50, 56, 58, 50, 56], modes_of("dddaaaaaa"), start=300.0)
    second = [dataclasses.replace(f, seq=100 + k) for k, f in enumerate(second)]
    conflict = dataclasses.replace(first[4], lat=first[4].lat + 1e-6)
    times = [600.0 + 2 * k for k in range(6)] + [800.0 + 2 * k for k in range(6)]  # a gap
    drifting = uniform_track(["drift"] * 12, times)
    drifting = [dataclasses.replace(f, seq=200 + k) for k, f in enumerate(drifting)]
    return [*first, *second, conflict, *drifting]


BASE = _base_set()


@pytest.fixture(scope="module")
def reference(policy):
    return _derived(BASE, policy)


def _derived(fixes, policy):
    v = drift_velocities(fixes)
    return {
        "segments": mode_segments(fixes),
        "fraction": actuated_fraction(fixes),
        "velocities": v,
        "events": detect_events(fixes, policies=[policy], now=at(3600)),
        "csv": velocities_csv(v),
        "netcdf": trajectory_netcdf("d", fixes, v),
    }


def _same(a, b):
    assert a["segments"] == b["segments"]
    assert a["fraction"] == b["fraction"]
    assert a["events"] == b["events"]
    assert a["csv"] == b["csv"] and a["netcdf"] == b["netcdf"]
    va, vb = a["velocities"], b["velocities"]
    for field in dataclasses.fields(DriftVelocities):
        assert np.array_equal(getattr(va, field.name), getattr(vb, field.name)), field.name


def test_the_base_set_exercises_every_derivation(reference):
    kinds = [e.kind for e in reference["events"]]
    assert {"danger", "target", "beached", "policy_mismatch", "stale"} <= set(kinds)
    assert len(set(reference["velocities"].segment)) >= 2
    assert 0 < reference["fraction"] < 1


@settings(max_examples=25, deadline=None)
@given(
    order=st.permutations(range(len(BASE))),
    repeats=st.lists(st.integers(0, len(BASE) - 1), max_size=15),
)
def test_any_permutation_and_duplication_gives_the_same_results(policy, reference, order, repeats):
    fixes = [BASE[k] for k in order] + [BASE[k] for k in repeats]
    _same(_derived(fixes, policy), reference)


# Resumed replays --------------------------------------------------------------------------------


def _stored_after(arrivals, policy):
    """Events a store keeps when it replays after each arrival from its last checkpoint (as
    the service's deriver does), starting over whenever a fix ordered before the checkpoint
    arrived; and how many of the replays were resumed."""
    seen, stored, checkpoint, resumed = [], set(), None, 0
    for batch in arrivals:
        seen.extend(batch)
        track = canonical_fixes(seen)
        if checkpoint is not None:
            earlier = sum(fix_key(f) < checkpoint.key for f in track)
            if earlier != checkpoint.count:
                checkpoint = None
        if checkpoint is None:
            replay = replay_events(track, policies=[policy], now=at(3600))
            stored = set(replay.events)
        else:
            tail = [f for f in track if fix_key(f) >= checkpoint.key]
            replay = replay_events(tail, policies=[policy], now=at(3600), since=checkpoint)
            stored = {e for e in stored if e.t < checkpoint.key[0]} | set(replay.events)
            resumed += 1
        checkpoint = replay.checkpoint
    return sorted(stored, key=lambda e: (e.fix_index, EVENT_KINDS.index(e.kind))), resumed


@settings(max_examples=40, deadline=None)
@given(cuts=st.sets(st.integers(1, len(BASE) - 1), max_size=12))
def test_replays_resumed_after_each_timely_batch_give_the_whole_tracks_events(
    policy, reference, cuts
):
    ordered = canonical_fixes(BASE)
    bounds = [0, *sorted(cuts), len(ordered)]
    arrivals = [ordered[a:b] for a, b in itertools.pairwise(bounds)]
    stored, resumed = _stored_after(arrivals, policy)
    assert stored == reference["events"]
    # The fixes are at distinct times: every replay after two fixes starts from a checkpoint.
    assert resumed == sum(a >= 2 for a in bounds[1:-1])


@settings(max_examples=40, deadline=None)
@given(
    order=st.permutations(range(len(BASE))),
    cuts=st.sets(st.integers(1, len(BASE) - 1), max_size=8),
)
def test_late_fixes_void_the_checkpoint_and_the_events_stay_those_of_the_whole_track(
    policy, reference, order, cuts
):
    shuffled = [BASE[k] for k in order]
    bounds = [0, *sorted(cuts), len(shuffled)]
    arrivals = [shuffled[a:b] for a, b in itertools.pairwise(bounds)]
    assert _stored_after(arrivals, policy)[0] == reference["events"]


def test_a_late_fix_at_the_checkpoints_time_but_before_its_fix_is_refused(policy):
    """Two fixes at one time: the checkpoint is at the first, so a late fix between them in
    (t, seq) order, which would change the beaching judgement of the fix before, voids it."""
    fixes = BEACHING[:5]
    twin = dataclasses.replace(fixes[4], seq=10)
    replay = replay_events([*fixes, twin], policies=[policy], now=LATER)
    assert replay.checkpoint.key == (fixes[4].t, 4) and replay.checkpoint.count == 4
    late = dataclasses.replace(fixes[3], seq=2, t=fixes[3].t + timedelta(seconds=1))
    with pytest.raises(InvalidInput, match=r"ordered before the checkpoint.*replay the whole"):
        replay_events([late, fixes[4]], policies=[policy], now=LATER, since=replay.checkpoint)
    with pytest.raises(InvalidInput, match="since must be a ReplayCheckpoint"):
        replay_events(fixes, policies=[policy], now=LATER, since={"count": 4})


def test_a_track_at_one_time_has_no_checkpoint_and_resuming_without_fixes_keeps_it(policy):
    same_time = [dataclasses.replace(BEACHING[0], seq=k) for k in range(3)]
    assert replay_events(same_time, policies=[policy], now=LATER).checkpoint is None
    checkpoint = replay_events(BEACHING, policies=[policy], now=LATER).checkpoint
    nothing = replay_events([], policies=[policy], now=LATER, since=checkpoint)
    assert nothing.events == [] and nothing.checkpoint is checkpoint
