"""Policy file v1, numpy side: round trip, conservative quantization, compactness, checks."""

import hashlib
import math
from datetime import UTC, datetime, timedelta, timezone

import numpy as np
import pytest
from scipy import ndimage

from app.core.errors import InvalidArray, InvalidInput
from app.core.onboard.format import HEADER_SIZE, MAX_CELLS, SECTION_HEADER_SIZE
from app.core.policyfile import (
    GridRef,
    PolicyData,
    PolicyMeta,
    Validity,
    decode,
    encode,
    policy_id,
)
from app.core.reach import optimal_heading

CREATED = datetime(2026, 5, 17, 6, 30, 12, 345678, tzinfo=UTC)
MAX_FINITE_S = 6553.4
HEADING_ANGLE_BOUND_DEG = 0.32  # half the widest gap between stable int8 pairs (0.318°)


def meta_for(nx, ny, dx=2.0, **overrides):
    fields = dict(
        grid=GridRef(32610, 624000.0, 4210000.0, dx, dx, nx, ny),
        a_max=1.0,
        b_max=0.3,
        a_push=0.5,
        validity=Validity("time_of_day", 79200.0, 14400.0),
        window="flood-2",
        path_choice="west",
        mission="Walnut Grove fork",
        created=CREATED,
    )
    fields.update(overrides)
    return PolicyMeta(**fields)


def river_policy(n=500, dx=2.0):
    """A 1 km meandering reach: distance-based MTTR fields, smooth like a solver's output."""
    y, x = np.mgrid[0:n, 0:n] * dx
    centreline = 500 + 150 * np.sin(2 * np.pi * y / 900)
    half_width = 180 + 30 * np.cos(2 * np.pi * y / 700)
    off = np.abs(x - centreline)
    shore, centre = off > half_width, off < 40
    V_shore = ndimage.distance_transform_edt(~shore) * dx / 0.5
    V_center = ndimage.distance_transform_edt(~centre) * dx / 0.7
    V_center[shore] = np.inf
    hx, hy = optimal_heading(V_center, dx)
    return PolicyData(meta_for(n, n, dx), V_shore, V_center, hx, hy, ~shore)


def random_policy(rng, nx=37, ny=23):
    V_shore = rng.uniform(0, 900, (ny, nx))
    V_center = rng.uniform(0, 60, (ny, nx))
    V_shore[rng.random((ny, nx)) < 0.1] = np.inf
    V_center[rng.random((ny, nx)) < 0.1] = np.inf
    angle = rng.uniform(-np.pi, np.pi, (ny, nx))
    hx, hy = np.cos(angle), np.sin(angle)
    undefined = rng.random((ny, nx)) < 0.1
    hx[undefined] = hy[undefined] = np.nan
    return PolicyData(meta_for(nx, ny), V_shore, V_center, hx, hy, rng.random((ny, nx)) < 0.8)


def roundtrip(policy, **kwargs):
    return decode(encode(policy, **kwargs))


# Round trip -------------------------------------------------------------------------------


@pytest.mark.parametrize("compress", [True, False])
def test_roundtrip_keeps_metadata_and_masks_and_bounds_the_errors(compress):
    policy = random_policy(np.random.default_rng(1))
    back = roundtrip(policy, compress=compress)
    assert back.meta == policy.meta
    assert back.meta.created == CREATED  # to the microsecond
    np.testing.assert_array_equal(back.safe, policy.safe)
    for name in ("V_shore", "V_center"):
        np.testing.assert_array_equal(
            np.isinf(getattr(back, name)), np.isinf(getattr(policy, name))
        )
    for name in ("V_shore", "V_center"):
        finite = np.isfinite(getattr(policy, name))
        assert np.all(np.abs(getattr(back, name)[finite] - getattr(policy, name)[finite]) < 0.1)
    undefined = np.isnan(policy.hx)
    np.testing.assert_array_equal(np.isnan(back.hx), undefined)
    np.testing.assert_array_equal(np.isnan(back.hy), undefined)
    cos = (back.hx * policy.hx + back.hy * policy.hy)[~undefined]
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < HEADING_ANGLE_BOUND_DEG
    assert np.allclose(np.hypot(back.hx, back.hy)[~undefined], 1.0, atol=1e-15)


def test_compressed_and_raw_files_decode_to_the_same_values():
    policy = random_policy(np.random.default_rng(2))
    a, b = roundtrip(policy), roundtrip(policy, compress=False)
    for name in ("V_shore", "V_center", "hx", "hy", "safe"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_decoded_policy_reencodes_to_identical_bytes():
    data = encode(random_policy(np.random.default_rng(3)))
    assert encode(decode(data)) == data


def test_every_heading_direction_survives_within_the_angle_bound():
    angle = np.linspace(-np.pi, np.pi, 200_000).reshape(400, 500)
    ny, nx = angle.shape
    policy = PolicyData(
        meta_for(nx, ny), np.zeros((ny, nx)), np.zeros((ny, nx)), np.cos(angle), np.sin(angle),
        np.ones((ny, nx), bool),
    )  # fmt: skip
    back = roundtrip(policy)
    error = np.abs((np.arctan2(back.hy, back.hx) - angle + np.pi) % (2 * np.pi) - np.pi)
    assert np.degrees(error.max()) < HEADING_ANGLE_BOUND_DEG
    assert np.degrees(error.max()) > 0.3  # the bound is tight, not loose


def test_meta_keeps_other_timezones_as_the_same_instant_in_utc():
    local = CREATED.astimezone(timezone(timedelta(hours=-7)))
    back = roundtrip(PolicyData(meta_for(3, 2, created=local), **arrays()))
    assert back.meta.created == CREATED
    assert back.meta.created.utcoffset() == timedelta(0)


# Quantization -----------------------------------------------------------------------------

EDGE_TIMES = np.array(
    [0.0, 1e-300, 0.05, 0.1, 0.3, 0.7, 0.29999999999999993, 0.30000000000000004, 7.95, 8.0,
     8.05, 299.95, 300.0, 300.04, 1234.5678, 6553.3, 6553.35, 6553.4, 6553.400000000001, 6553.45,
     6553.5, 1e4, 1e300, np.inf]
)  # fmt: skip


def constant_policy(V_shore, V_center):
    ny, nx = V_shore.shape
    return PolicyData(
        meta_for(nx, ny), V_shore, V_center, np.ones((ny, nx)), np.zeros((ny, nx)),
        np.ones((ny, nx), bool),
    )  # fmt: skip


@pytest.fixture(scope="module")
def quantized():
    rng = np.random.default_rng(5)
    times = np.concatenate([EDGE_TIMES, rng.uniform(0, 7000, 4000), np.arange(0, 65535) / 10])
    times = np.concatenate([times, np.nextafter(times, 0), np.nextafter(times, np.inf)])
    times = np.resize(times, (len(times) // 100 + 1) * 100).reshape(-1, 100)
    back = roundtrip(constant_policy(times, times))
    return times, back.V_shore, back.V_center


def test_v_shore_rounds_down_to_a_tenth_and_saturates_at_the_largest_code(quantized):
    times, shore, _ = quantized
    assert np.all(shore <= times)  # never more time before the bank than there is
    below = times < MAX_FINITE_S
    assert np.all(times[below] - shore[below] < 0.1 + 1e-9)
    assert np.all(shore[np.isfinite(times) & ~below] == MAX_FINITE_S)
    assert np.all(np.isinf(shore[np.isinf(times)]))


def test_v_center_rounds_up_to_a_tenth_and_overflows_to_infinity(quantized):
    times, _, center = quantized
    assert np.all(center >= times)  # the centre is never nearer than reported
    kept = times <= MAX_FINITE_S
    assert np.all(center[kept] - times[kept] < 0.1 + 1e-9)
    assert np.all(np.isinf(center[~kept]))


def test_exact_tenths_survive_both_roundings():
    tenths = np.arange(0, 65535) / 10
    back = roundtrip(constant_policy(tenths.reshape(-1, 5), tenths.reshape(-1, 5)))
    np.testing.assert_array_equal(back.V_shore.ravel(), tenths)
    np.testing.assert_array_equal(back.V_center.ravel(), tenths)


def test_quantization_only_shrinks_the_target_and_grows_the_danger_region():
    policy = random_policy(np.random.default_rng(6), 200, 150)
    back = roundtrip(policy)
    L = (policy.V_center <= 8) & policy.safe
    L_back = (back.V_center <= 8) & back.safe
    assert np.all(L_back <= L)
    assert np.all((back.V_shore <= 300) >= (policy.V_shore <= 300))


# Size and identity -----------------------------------------------------------------------


def test_raw_size_is_six_bytes_per_cell_plus_the_bit_plane():
    policy = random_policy(np.random.default_rng(7), 41, 29)
    cells = 41 * 29
    expected = HEADER_SIZE + 4 * SECTION_HEADER_SIZE + 6 * cells + math.ceil(cells / 8)
    assert len(encode(policy, compress=False)) == expected


def test_a_one_kilometre_reach_at_two_metres_fits_a_gsm_download():
    policy = river_policy()
    raw, packed = encode(policy, compress=False), encode(policy)
    assert len(raw) > 1_500_000
    assert len(packed) < 120_000  # measured 66 kB: about 20 s at 3 kB/s (GPRS)
    np.testing.assert_array_equal(decode(packed).V_shore, decode(raw).V_shore)


def test_policy_id_is_the_sha256_of_the_file_and_tracks_content():
    policy = random_policy(np.random.default_rng(8))
    data = encode(policy)
    assert policy_id(data) == hashlib.sha256(data).hexdigest()
    assert policy_id(encode(policy)) == policy_id(data)  # encoding is deterministic
    other = PolicyData(
        meta_for(37, 23, window="ebb-1"),
        policy.V_shore, policy.V_center, policy.hx, policy.hy, policy.safe,
    )  # fmt: skip
    assert policy_id(encode(other)) != policy_id(data)


# Input checks ----------------------------------------------------------------------------


def test_policy_arrays_are_read_only_copies():
    V = np.zeros((2, 3))
    policy = constant_policy(V, V)
    V[0, 0] = 5.0
    assert policy.V_shore[0, 0] == 0.0
    with pytest.raises(ValueError, match="read-only"):
        policy.V_center[0, 0] = 1.0


def arrays(ny=2, nx=3):
    return dict(
        V_shore=np.zeros((ny, nx)), V_center=np.zeros((ny, nx)), hx=np.ones((ny, nx)),
        hy=np.zeros((ny, nx)), safe=np.ones((ny, nx), bool),
    )  # fmt: skip


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("V_shore", np.zeros((3, 3)), "shape"),
        ("V_center", np.full((2, 3), np.nan), "NaN"),
        ("V_shore", -np.ones((2, 3)), "≥ 0"),
        ("V_center", np.full((2, 3), -np.inf), "≥ 0"),
        ("hx", np.array([[np.nan, 1, 1], [1, 1, 1]]), "same cells"),
        ("hx", np.full((2, 3), 0.5), "unit"),
        ("safe", np.ones((2, 3)), "bool"),
    ],
)
def test_bad_policy_arrays_are_rejected_by_name(name, value, message):
    fields = arrays() | {name: value}
    with pytest.raises(InvalidArray, match=message):
        PolicyData(meta_for(3, 2), **fields)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (dict(b_max=1.0), "b_max"),
        (dict(a_push=0.0), "a_push"),
        (dict(a_max=float("nan")), "a_max"),
        (dict(center_s=-1.0), "center_s"),
        (dict(window="é" * 17), "34 bytes"),
        (dict(mission="m" * 65), "at most 64"),
        (dict(path_choice="a\0b"), "NUL"),
        (dict(created=datetime(2026, 1, 1)), "timezone-aware"),
        (dict(validity=None), "Validity"),
    ],
)
def test_bad_metadata_is_rejected_by_name(overrides, message):
    with pytest.raises(InvalidInput, match=message):
        meta_for(3, 2, **overrides)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((3857, 0.0, 0.0, 2.0, 2.0, 3, 2), "UTM"),
        ((32610, 0.0, 0.0, 0.0, 2.0, 3, 2), "dx"),
        ((32610, 0.0, math.inf, 2.0, 2.0, 3, 2), "y0"),
        ((32610, 0.0, 0.0, 2.0, 2.0, 1, 2), "nx"),
        ((32610, 0.0, 0.0, 2.0, 2.0, 3, 2.5), "ny"),
        ((32610, 0.0, 0.0, 2.0, 2.0, 8192, 8192), str(MAX_CELLS)),
    ],
)
def test_bad_georeference_is_rejected_by_name(args, message):
    with pytest.raises(InvalidInput, match=message):
        GridRef(*args)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("tide", 0.0, 1.0), "kind"),
        (("time_of_day", 0.0, 86400.0), "< 86400"),
        (("tidal_phase", -1.0, 10.0), "≥ 0"),
        (("tidal_phase", 0.0, 360.0), "< 360"),
    ],
)
def test_bad_validity_is_rejected_by_name(args, message):
    with pytest.raises(InvalidInput, match=message):
        Validity(*args)


def test_encode_rejects_what_is_not_a_policy():
    with pytest.raises(InvalidInput, match="PolicyData"):
        encode({"V_shore": []})
