"""Conformance of the stdlib on-board reference (what firmware ports) with the numpy codec.

Firmware authors: every test here states a behaviour your port must reproduce: cell values and
codes identical to the numpy decoder, conservative bilinear lookups, Fig. 5's transitions,
policy selection across midnight, and rejection of corrupted, truncated and hostile files.
"""

import ast
import math
import struct
import subprocess
import sys
import tracemalloc
import zlib
from array import array
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyproj
import pytest

from app.core.errors import InvalidInput, PolicyFormatError
from app.core.onboard import (
    DEFAULT_HOLD_S,
    MAX_HOLD_S,
    Controller,
    GridRef,
    Mode,
    OnboardPolicy,
    PolicyMeta,
    Validity,
    grid_to_true_bearing,
    meridian_convergence,
    seconds_of_day,
    select_policy,
    utm_forward,
)
from app.core.onboard.format import (
    HEADER_SIZE,
    MAX_CELLS,
    SECTION_HEADER_SIZE,
    TIME_INF,
    build,
    decode_time,
)
from app.core.policyfile import PolicyData, decode, encode

ONBOARD = Path(__file__).resolve().parents[2] / "app" / "core" / "onboard"
EPSG = 32610  # UTM 10N: the Sacramento–San Joaquin delta
X0, Y0 = 624000.0, 4210000.0


def meta_for(nx, ny, dx=2.0, **overrides):
    fields = dict(
        grid=GridRef(EPSG, X0, Y0, dx, dx, nx, ny),
        a_max=1.0,
        b_max=0.3,
        a_push=0.5,
        validity=Validity("time_of_day", 0.0, 43200.0),
        window="ebb",
        path_choice="east",
        mission="conformance",
        created=datetime(2026, 5, 17, tzinfo=UTC),
    )
    fields.update(overrides)
    return PolicyMeta(**fields)


def sample_policy(seed=0, nx=41, ny=27):
    """Smooth fields with ∞ patches, undefined headings and unsafe cells: every code path."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:ny, 0:nx].astype(float)
    V_shore = 3 * np.hypot(x - nx / 3, y - ny / 2) + rng.uniform(0, 0.5, (ny, nx))
    V_center = 0.7 * np.abs(x - nx / 2) + rng.uniform(0, 0.5, (ny, nx))
    V_shore[rng.random((ny, nx)) < 0.08] = np.inf
    V_center[rng.random((ny, nx)) < 0.08] = np.inf
    angle = np.arctan2(ny / 2 - y, nx / 2 - x) + rng.uniform(-0.3, 0.3, (ny, nx))
    hx, hy = np.cos(angle), np.sin(angle)
    undefined = rng.random((ny, nx)) < 0.08
    hx[undefined] = hy[undefined] = np.nan
    safe = rng.random((ny, nx)) < 0.85
    return PolicyData(meta_for(nx, ny), V_shore, V_center, hx, hy, safe)


@pytest.fixture(scope="module")
def sample():
    data = encode(sample_policy())
    return data, decode(data), OnboardPolicy.decode(data)


DECODERS = {"numpy": decode, "onboard": OnboardPolicy.decode}


# Standard library only --------------------------------------------------------------------


def test_onboard_modules_import_only_the_standard_library():
    for path in sorted(ONBOARD.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                ours = name == "app.core.errors" or name.startswith("app.core.onboard")
                assert ours or name.split(".")[0] in sys.stdlib_module_names, (path.name, name)


def test_onboard_decodes_and_steers_with_numpy_unimportable(tmp_path, sample):
    """Run in a fresh interpreter where ``import numpy`` fails, as on a firmware port's
    Python: ``app.core.onboard`` and the package initializers above it import without it."""
    data = sample[0]
    path = tmp_path / "policy.bin"
    path.write_bytes(data)
    x, y = X0 + 20.3, Y0 + 12.7
    code = f"""
import sys

class NoNumpy:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "numpy":
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)

sys.meta_path.insert(0, NoNumpy())
try:
    import numpy
except ModuleNotFoundError:
    pass
else:
    raise AssertionError("numpy is still importable")
from app.core.onboard import Controller, OnboardPolicy
policy = OnboardPolicy.decode(open({str(path)!r}, "rb").read())
mode, heading = Controller(policy).step(({x!r}, {y!r}), "actuate", t=0.0)
print(policy.v_shore_at({x!r}, {y!r}), mode, heading)
assert not any(m.split(".")[0] == "numpy" for m in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    in_process = OnboardPolicy.decode(data)
    mode, heading = Controller(in_process).step((x, y), "actuate", t=0.0)
    assert out.stdout.strip() == f"{in_process.v_shore_at(x, y)!r} {mode} {heading}"


# Cells: the two decoders agree exactly ---------------------------------------------------


def test_every_cell_matches_the_numpy_decoder(sample):
    _, ref, onboard = sample
    ny, nx = ref.V_shore.shape
    for j in range(ny):
        for i in range(nx):
            assert onboard.cell_v_shore(j, i) == ref.V_shore[j, i]
            assert onboard.cell_v_center(j, i) == ref.V_center[j, i]
            assert onboard.cell_safe(j, i) == ref.safe[j, i]
            heading = onboard.cell_heading(j, i)
            if np.isnan(ref.hx[j, i]):
                assert heading is None
            else:
                assert heading == (ref.hx[j, i], ref.hy[j, i])  # bit for bit


def test_codes_match_the_numpy_decoder_on_a_full_size_reach():
    rng = np.random.default_rng(3)
    n = 500
    V = np.cumsum(rng.uniform(0, 0.8, (n, n)), axis=1)
    V[rng.random((n, n)) < 0.01] = np.inf
    angle = rng.uniform(-np.pi, np.pi, (n, n))
    data = encode(PolicyData(meta_for(n, n), V, V, np.cos(angle), np.sin(angle), V < 100))
    ref, onboard = decode(data), OnboardPolicy.decode(data)
    shore = np.array([decode_time(c) for c in onboard.v_shore]).reshape(n, n)
    center = np.array([decode_time(c) for c in onboard.v_center]).reshape(n, n)
    np.testing.assert_array_equal(shore, ref.V_shore)
    np.testing.assert_array_equal(center, ref.V_center)
    assert np.all(shore <= V) and np.all(center >= V)
    codes = np.frombuffer(onboard.heading, dtype=np.int8).reshape(n, n, 2).astype(float)
    norm = np.sqrt(codes[..., 0] ** 2 + codes[..., 1] ** 2)
    np.testing.assert_array_equal(codes[..., 0] / norm, ref.hx)
    np.testing.assert_array_equal(codes[..., 1] / norm, ref.hy)


# Positions: conservative bilinear lookups ------------------------------------------------


def reference_lookup(policy: PolicyData, x, y):
    """Vectorized numpy statement of the lookup rules in app/core/onboard/policy.py."""
    g = policy.meta.grid
    fx, fy = (x - g.x0) / g.dx, (y - g.y0) / g.dy
    inside = (fx >= 0) & (fx <= g.nx - 1) & (fy >= 0) & (fy <= g.ny - 1)
    fx, fy = np.where(inside, fx, 0.0), np.where(inside, fy, 0.0)
    i = np.minimum(np.floor(fx), g.nx - 2).astype(int)
    j = np.minimum(np.floor(fy), g.ny - 2).astype(int)
    tx, ty = fx - i, fy - j
    jj = np.stack([j, j, j + 1, j + 1], axis=-1)
    ii = np.stack([i, i + 1, i, i + 1], axis=-1)
    w = np.stack([(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty], axis=-1)
    S, C = policy.V_shore[jj, ii], policy.V_center[jj, ii]
    blend = (w * np.where(np.isinf(S), 0, S)).sum(-1)
    shore = np.where(inside, np.where(np.isinf(S).any(-1), S.min(-1), blend), 0.0)
    blend = (w * np.where(np.isinf(C), 0, C)).sum(-1)
    center = np.where(inside & ~np.isinf(C).any(-1), blend, np.inf)
    safe = inside & policy.safe[jj, ii].all(-1)
    hx, hy = policy.hx[jj, ii], policy.hy[jj, ii]
    defined = ~np.isnan(hx)
    hx = (w * np.where(defined, hx, 0)).sum(-1)
    hy = (w * np.where(defined, hy, 0)).sum(-1)
    norm = np.hypot(hx, hy)
    defined = inside & (norm >= 1e-6)
    norm = np.where(defined, norm, 1.0)
    return shore, center, safe, hx / norm, hy / norm, defined


def probe_points(policy, rng, count=4000):
    g = policy.meta.grid
    x = rng.uniform(g.x0 - 3 * g.dx, g.x0 + (g.nx + 2) * g.dx, count)
    y = rng.uniform(g.y0 - 3 * g.dy, g.y0 + (g.ny + 2) * g.dy, count)
    # Cell centres, the outermost edges exactly, just beyond them.
    cx = g.x0 + g.dx * rng.integers(0, g.nx, 200)
    cy = g.y0 + g.dy * rng.integers(0, g.ny, 200)
    far_x, far_y = g.x0 + (g.nx - 1) * g.dx, g.y0 + (g.ny - 1) * g.dy
    edge_x = np.array([g.x0, far_x, far_x, g.x0, np.nextafter(g.x0, 0), far_x + 1e-6])
    edge_y = np.array([g.y0, far_y, g.y0, far_y, g.y0 + 1.0, g.y0 + 1.0])
    return np.concatenate([x, cx, edge_x]), np.concatenate([y, cy, edge_y])


def test_lookups_agree_with_a_numpy_reference_at_random_points(sample):
    _, ref, onboard = sample
    x, y = probe_points(ref, np.random.default_rng(11))
    shore, center, safe, hx, hy, defined = reference_lookup(ref, x, y)
    assert 0 < np.isinf(center).mean() < 1 and 0 < safe.mean() < 1  # all branches exercised
    for k in range(len(x)):
        assert onboard.v_shore_at(x[k], y[k]) == pytest.approx(shore[k], rel=1e-12, abs=1e-12)
        assert onboard.v_center_at(x[k], y[k]) == pytest.approx(center[k], rel=1e-12)
        assert onboard.safe_at(x[k], y[k]) == safe[k]
        heading = onboard.heading_at(x[k], y[k])
        if defined[k]:
            assert heading == pytest.approx((hx[k], hy[k]), abs=1e-12)
        else:
            assert heading is None


def two_by_two(V_shore, V_center, safe=(True,) * 4, headings=((1.0, 0.0),) * 4):
    """A 2×2 policy; corners listed [0,0], [0,1], [1,0], [1,1]."""
    shape = (2, 2)
    hx = np.array([h[0] for h in headings]).reshape(shape)
    hy = np.array([h[1] for h in headings]).reshape(shape)
    policy = PolicyData(
        meta_for(2, 2, dx=10.0), np.reshape(V_shore, shape), np.reshape(V_center, shape),
        hx, hy, np.reshape(safe, shape),
    )  # fmt: skip
    return OnboardPolicy.decode(encode(policy))


def test_infinite_corners_make_lookups_assume_danger():
    inf = math.inf
    p = two_by_two([100.0, 200.0, inf, 400.0], [1.0, 2.0, 3.0, inf])
    x, y = X0 + 5.0, Y0 + 5.0  # the cell's middle: weights ¼
    assert p.v_shore_at(x, y) == 100.0  # min of the finite corners, not a blend with ∞
    assert p.v_center_at(x, y) == inf  # one unreachable corner: the centre is unreachable
    p = two_by_two([inf] * 4, [1.0, 2.0, 3.0, 4.0])
    assert p.v_shore_at(x, y) == inf
    assert p.v_center_at(x, y) == pytest.approx(2.5)


def test_one_unsafe_corner_makes_the_position_unsafe_and_outside_is_danger():
    p = two_by_two([500.0] * 4, [1.0] * 4, safe=(True, True, True, False))
    assert not p.safe_at(X0 + 1.0, Y0 + 1.0)
    assert not p.in_target(X0 + 1.0, Y0 + 1.0)
    for x, y in [(X0 - 0.01, Y0), (X0 + 10.01, Y0 + 5), (X0 + 5, Y0 + 10.01), (math.nan, Y0)]:
        assert p.v_shore_at(x, y) == 0.0
        assert p.v_center_at(x, y) == math.inf
        assert p.heading_at(x, y) is None
        assert p.in_danger(x, y)


def test_heading_blends_defined_corners_and_is_none_when_they_cancel():
    nan = (math.nan, math.nan)
    p = two_by_two([500.0] * 4, [50.0] * 4, headings=[(1.0, 0.0), (0.0, 1.0), nan, nan])
    assert p.heading_at(X0 + 5.0, Y0 + 5.0) == pytest.approx((2**-0.5, 2**-0.5))
    p = two_by_two([500.0] * 4, [50.0] * 4, headings=[(1.0, 0.0), (-1.0, 0.0), nan, nan])
    assert p.heading_at(X0 + 5.0, Y0 + 5.0) is None
    assert p.heading_at(X0 + 5.0, Y0 + 10.0) is None  # only undefined corners carry weight


# Controller: Fig. 5 ----------------------------------------------------------------------

# Blocks of 3×3 cells, probed at a cell centre whose 2×2 stencil stays inside the block.
BLOCKS = {
    #               V_shore  V_center safe  heading angle (deg; None = undefined)
    "neutral": (1000.0, 100.0, True, 0.0),
    "danger": (100.0, 100.0, True, 60.0),
    "target": (1000.0, 5.0, True, 120.0),
    "both": (100.0, 5.0, True, 180.0),  # in both threshold sets: L wins, D excludes L
    "both_unsafe": (100.0, 5.0, False, 240.0),  # not in C, so not in L: danger
    "danger_no_heading": (100.0, math.inf, True, None),
    "at_thresholds": (300.0, 8.0, True, 300.0),  # V ≤ threshold includes equality: L
}


@pytest.fixture(scope="module")
def blocks():
    nx, ny = 3 * len(BLOCKS), 3
    arrays = {name: np.zeros((ny, nx)) for name in ("V_shore", "V_center", "hx", "hy")}
    safe = np.zeros((ny, nx), bool)
    for b, (shore, center, is_safe, angle) in enumerate(BLOCKS.values()):
        cols = slice(3 * b, 3 * b + 3)
        arrays["V_shore"][:, cols] = shore
        arrays["V_center"][:, cols] = center
        safe[:, cols] = is_safe
        a = math.nan if angle is None else math.radians(angle)
        arrays["hx"][:, cols], arrays["hy"][:, cols] = math.cos(a), math.sin(a)
    return PolicyData(meta_for(nx, ny), safe=safe, **arrays)


def block_position(name, meta):
    b = list(BLOCKS).index(name)
    return meta.grid.x0 + (3 * b + 1) * meta.grid.dx, meta.grid.y0 + meta.grid.dy


DRIFT, ACTUATE = Mode.DRIFT, Mode.ACTUATE
TRANSITIONS = [
    # mode, where, new mode, steers (heading expected)
    (DRIFT, "neutral", DRIFT, False),
    (DRIFT, "danger", ACTUATE, True),
    (DRIFT, "target", DRIFT, False),
    (DRIFT, "both", DRIFT, False),
    (DRIFT, "both_unsafe", ACTUATE, True),
    (DRIFT, "danger_no_heading", DRIFT, False),  # nothing to steer, no bearing held
    (DRIFT, "at_thresholds", DRIFT, False),
    (ACTUATE, "neutral", ACTUATE, True),
    (ACTUATE, "danger", ACTUATE, True),
    (ACTUATE, "target", DRIFT, False),
    (ACTUATE, "both", DRIFT, False),
    (ACTUATE, "both_unsafe", ACTUATE, True),
    (ACTUATE, "danger_no_heading", DRIFT, False),
    (ACTUATE, "at_thresholds", DRIFT, False),
]


@pytest.mark.parametrize(("mode", "where", "expected", "steers"), TRANSITIONS)
def test_controller_implements_every_transition_of_fig_5(blocks, mode, where, expected, steers):
    controller = Controller(OnboardPolicy.decode(encode(blocks)))
    position = block_position(where, blocks.meta)
    new_mode, heading = controller.step(position, mode.value, t=0.0)  # strings are accepted
    assert new_mode is expected
    if steers:
        angle = math.radians(BLOCKS[where][3])
        assert heading == pytest.approx((math.cos(angle), math.sin(angle)), abs=0.006)
    else:
        assert heading is None


def test_thresholds_come_from_the_policy(blocks):
    strict = PolicyData(
        meta_for(blocks.meta.grid.nx, blocks.meta.grid.ny, center_s=4.0, shore_s=50.0),
        blocks.V_shore, blocks.V_center, blocks.hx, blocks.hy, blocks.safe,
    )  # fmt: skip
    controller = Controller(OnboardPolicy.decode(encode(strict)))
    assert controller.step(block_position("danger", strict.meta), DRIFT, t=0.0)[0] is DRIFT
    assert controller.step(block_position("target", strict.meta), ACTUATE, t=2.0)[0] is ACTUATE


def test_controller_rejects_what_is_not_a_fix_a_time_a_mode_or_a_policy(blocks):
    controller = Controller(OnboardPolicy.decode(encode(blocks)))
    neutral = block_position("neutral", blocks.meta)
    with pytest.raises(InvalidInput, match="mode"):
        controller.step(neutral, "motoring", t=0.0)
    for t in (math.nan, math.inf, None, True, "0"):
        with pytest.raises(InvalidInput, match="t must be a finite number"):
            controller.step(neutral, DRIFT, t=t)
    for position in ((1.0, 2.0, 3.0), 5.0, "fix"):
        with pytest.raises(InvalidInput, match="position must be"):
            controller.step(position, DRIFT, t=0.0)
    with pytest.raises(InvalidInput, match="x must be a number"):
        controller.step(("1", 2.0), DRIFT, t=0.0)
    with pytest.raises(InvalidInput, match="lat must be a number"):
        controller.step_lonlat(-121.5, "38.0", DRIFT, t=0.0)
    with pytest.raises(InvalidInput, match="OnboardPolicy"):
        Controller(blocks)
    for hold_s in (-1.0, MAX_HOLD_S + 1, math.nan, math.inf, True, "30"):
        with pytest.raises(InvalidInput, match=r"hold_s must be a number of seconds in \[0, "):
            Controller(controller.policy, hold_s=hold_s)
    assert Controller(controller.policy, hold_s=MAX_HOLD_S).hold_s == MAX_HOLD_S


def test_step_lonlat_projects_the_fix_into_the_policy_zone(sample):
    _, ref, onboard = sample
    to_lonlat = pyproj.Transformer.from_crs(EPSG, 4326, always_xy=True)
    for x, y in zip(*probe_points(ref, np.random.default_rng(5), 200), strict=True):
        lon, lat = to_lonlat.transform(x, y)
        projected = utm_forward(lon, lat, EPSG)
        assert math.dist(projected, (x, y)) < 1e-3
        for mode in Mode:
            expected = Controller(onboard).step(projected, mode, t=0.0)
            assert Controller(onboard).step_lonlat(lon, lat, mode, t=0.0) == expected


def test_closed_loop_drifter_stays_off_the_bank_and_cycles_between_modes():
    """A straight channel with banks at x < 20 m and x > 180 m, centre band |x − 100| < 10 m,
    current 0.3 m/s towards the east bank, thrust 1 m/s. D starts where V_shore ≤ 100 s
    (x ≥ 130 m), L where V_center ≤ 8 s (|x − 100| ≤ 10 + 8·0.7 m)."""
    nx, ny, dx = 101, 5, 2.0
    x = np.arange(nx) * dx
    bank = np.minimum(x - 20, 180 - x)
    V_shore = np.tile(np.maximum(bank, 0) / 0.5, (ny, 1))
    V_center = np.tile(
        np.where(bank > 0, np.maximum(np.abs(x - 100) - 10, 0) / 0.7, np.inf), (ny, 1)
    )
    hx = np.tile(np.sign(100 - x) + (x == 100), (ny, 1))
    meta = meta_for(nx, ny, dx, shore_s=100.0, grid=GridRef(EPSG, 0.0, 0.0, dx, dx, nx, ny))
    policy = PolicyData(meta, V_shore, V_center, hx, np.zeros((ny, nx)), np.tile(bank > 0, (ny, 1)))
    controller = Controller(OnboardPolicy.decode(encode(policy)))
    px, mode, dt, onsets, offsets, track = 100.0, DRIFT, 0.5, [], [], []
    for k in range(2000):
        new_mode, heading = controller.step((px, 4.0), mode, t=k * dt)
        if new_mode is not mode:
            (onsets if new_mode is ACTUATE else offsets).append(px)
        mode = new_mode
        thrust = heading[0] * meta.a_max if mode is ACTUATE else 0.0
        px += (0.3 + thrust) * dt
        track.append(px)
    assert len(onsets) >= 5 and len(offsets) >= 5
    assert all(129.95 <= p < 130.0 + 0.3 * dt + 1e-9 for p in onsets)
    # V_center rounds up by < 0.1 s, so drifting may resume up to 0.07 m early.
    assert all(115.6 - 0.1 * 0.7 - 0.7 * dt - 1e-9 <= p <= 115.6 + 1e-9 for p in offsets)
    cycling = track[len(track) // 2 :]
    assert 115.0 < min(cycling) and max(track) < 130.2  # far from both banks (20 m, 180 m)


# Controller: lost or invalid fixes -------------------------------------------------------
#
# A valid fix is finite and on the grid. Without one, or where L* is undefined, the controller
# steers the heading of the last valid fix for at most hold_s after it, and only if it was
# actuating since; otherwise, and afterwards, the motors are off (drift, no heading).


def block_controller(blocks, **options):
    return Controller(OnboardPolicy.decode(encode(blocks)), **options)


def heading_of(name):
    angle = math.radians(BLOCKS[name][3])
    return math.cos(angle), math.sin(angle)


def lost_fixes(meta):
    """No fix, NaN, ∞ and positions off the grid (beyond its edges, and in the half-cell rim
    between the outermost cell centres and the cell edges)."""
    g = meta.grid
    return [
        None,
        (math.nan, math.nan),
        (math.nan, g.y0 + g.dy),
        (g.x0 + g.dx, math.inf),
        (-math.inf, g.y0),
        (g.x0 - 50.0, g.y0 + g.dy),
        (g.x0 + g.dx, g.y0 + (g.ny - 1) * g.dy + 0.4 * g.dy),
        (np.nextafter(g.x0, -math.inf), g.y0),
    ]


@pytest.mark.parametrize("mode", [DRIFT, ACTUATE])
def test_a_lost_fix_with_no_bearing_held_turns_the_motors_off(blocks, mode):
    """A fresh controller (or one that last drifted) has nothing to steer: it drifts, whatever
    mode it is told; before, NaN compared false everywhere and gave actuate without a heading."""
    for k, position in enumerate(lost_fixes(blocks.meta)):
        controller = block_controller(blocks)
        assert controller.step(position, mode, t=2.0 * k) == (DRIFT, None), position
        assert controller.held is None


def test_a_lost_fix_after_drifting_outside_d_keeps_drifting(blocks):
    controller = block_controller(blocks)
    assert controller.step(block_position("neutral", blocks.meta), DRIFT, t=0.0) == (DRIFT, None)
    for k, position in enumerate(lost_fixes(blocks.meta), start=1):
        assert controller.step(position, DRIFT, t=2.0 * k) == (DRIFT, None)


def test_a_lost_fix_after_reaching_l_keeps_drifting(blocks):
    controller = block_controller(blocks)
    mode, heading = controller.step(block_position("danger", blocks.meta), DRIFT, t=0.0)
    assert mode is ACTUATE and controller.held.heading == heading
    assert controller.step(block_position("target", blocks.meta), mode, t=2.0) == (DRIFT, None)
    assert controller.held is None  # the recovery is over: nothing left to hold
    assert controller.step((math.nan, math.nan), DRIFT, t=4.0) == (DRIFT, None)


def test_a_fix_lost_while_actuating_in_d_holds_the_heading_for_hold_s_then_drifts(blocks):
    controller = block_controller(blocks)
    assert controller.hold_s == DEFAULT_HOLD_S == 30.0
    mode, heading = controller.step(block_position("danger", blocks.meta), DRIFT, t=100.0)
    assert mode is ACTUATE and heading == pytest.approx(heading_of("danger"), abs=0.006)
    lost = lost_fixes(blocks.meta)
    for k, position in enumerate(lost, start=1):
        t = 100.0 + 30.0 * k / len(lost)  # the last one exactly 30 s after the valid fix
        mode, held = controller.step(position, mode, t=t)
        assert (mode, held) == (ACTUATE, heading), (t, position)  # that fix's heading, as is
    assert t == 130.0
    assert controller.step(None, ACTUATE, t=130.001) == (DRIFT, None)
    # Over for good: a later loss does not bring the stale bearing back.
    assert controller.step((math.nan, math.nan), DRIFT, t=130.002) == (DRIFT, None)


def test_the_bound_runs_from_the_last_valid_fix_and_a_valid_fix_resumes_fig_5(blocks):
    controller = block_controller(blocks)
    mode, first = controller.step(block_position("danger", blocks.meta), DRIFT, t=0.0)
    assert controller.step(None, mode, t=20.0) == (ACTUATE, first)
    # A valid fix again: the automaton as usual (actuating in neutral water steers L* there),
    # and the hold now runs from this fix.
    mode, second = controller.step(block_position("neutral", blocks.meta), mode, t=25.0)
    assert mode is ACTUATE and second == pytest.approx(heading_of("neutral"), abs=0.006)
    assert controller.step(None, mode, t=55.0) == (ACTUATE, second)
    assert controller.step(None, mode, t=55.5) == (DRIFT, None)
    # Valid again after the hold expired: drifting into D actuates on L* there.
    mode, third = controller.step(block_position("danger", blocks.meta), DRIFT, t=60.0)
    assert mode is ACTUATE and third == first


def test_actuating_where_no_heading_is_defined_holds_the_last_one_for_hold_s(blocks):
    """Before, the heading was None there ("keep the previous bearing"), for ever."""
    controller = block_controller(blocks)
    mode, heading = controller.step(block_position("danger", blocks.meta), DRIFT, t=0.0)
    nowhere = block_position("danger_no_heading", blocks.meta)
    assert controller.step(nowhere, mode, t=10.0) == (ACTUATE, heading)
    assert controller.step(nowhere, ACTUATE, t=30.0) == (ACTUATE, heading)
    assert controller.step(nowhere, ACTUATE, t=32.0) == (DRIFT, None)
    assert controller.step(nowhere, DRIFT, t=34.0) == (DRIFT, None)  # in D, still nothing


def test_hold_s_sets_the_bound_and_zero_never_holds(blocks):
    danger = block_position("danger", blocks.meta)
    controller = block_controller(blocks, hold_s=5.0)
    mode, heading = controller.step(danger, DRIFT, t=0.0)
    assert controller.step(None, mode, t=5.0) == (ACTUATE, heading)
    assert controller.step(None, mode, t=5.5) == (DRIFT, None)
    controller = block_controller(blocks, hold_s=0.0)
    mode, heading = controller.step(danger, DRIFT, t=0.0)
    assert mode is ACTUATE and controller.step(None, mode, t=0.5) == (DRIFT, None)


def test_the_held_bearing_carries_over_a_policy_swap_and_fix_times_must_not_decrease(blocks):
    controller = block_controller(blocks)
    mode, heading = controller.step(block_position("danger", blocks.meta), DRIFT, t=10.0)
    controller.policy = OnboardPolicy.decode(encode(blocks))  # the next tidal window
    assert controller.step(None, mode, t=12.0) == (ACTUATE, heading)
    with pytest.raises(InvalidInput, match=r"t = 9\.0 s is before the fix at 10\.0 s"):
        controller.step(None, mode, t=9.0)


def test_step_lonlat_takes_a_missing_or_garbled_fix_as_lost(blocks):
    controller = block_controller(blocks)
    x, y = block_position("danger", blocks.meta)
    lon, lat = pyproj.Transformer.from_crs(EPSG, 4326, always_xy=True).transform(x, y)
    garbled = [
        (math.nan, lat), (lon, math.nan), (None, lat), (lon, None), (math.inf, lat),
        (lon, -math.inf), (lon, 90.0), (lon, -95.0), (lon + 10.0, lat),  # the last off the grid
    ]  # fmt: skip
    for lon_, lat_ in garbled:
        assert Controller(controller.policy).step_lonlat(lon_, lat_, DRIFT, t=0.0) == (DRIFT, None)
    mode, heading = controller.step_lonlat(lon, lat, DRIFT, t=0.0)
    assert mode is ACTUATE and heading == pytest.approx(heading_of("danger"), abs=0.006)
    for k, (lon_, lat_) in enumerate(garbled, start=1):
        assert controller.step_lonlat(lon_, lat_, mode, t=float(k)) == (ACTUATE, heading)
    assert controller.step_lonlat(math.nan, math.nan, mode, t=31.0) == (DRIFT, None)


# Policy selection by time of day ---------------------------------------------------------


class Named:
    """Stands in for a decoded policy: selection only reads ``meta.validity``."""

    def __init__(self, name, kind, start, end):
        self.name = name
        self.meta = meta_for(2, 2, validity=Validity(kind, start, end))


H = 3600.0
WINDOWS = [
    Named("night", "time_of_day", 22 * H, 4 * H),  # wraps midnight
    Named("morning", "time_of_day", 4 * H, 10 * H),
    Named("afternoon", "time_of_day", 12 * H, 20 * H),
    Named("spring", "tidal_phase", 90.0, 270.0),
]


@pytest.mark.parametrize(
    ("hour", "expected"),
    [
        (23.0, "night"),
        (0.0, "night"),
        (3.99, "night"),
        (4.0, "morning"),  # ranges are [start, end)
        (9.5, "morning"),
        (10.9, "morning"),  # gap 10–12 h: 0.9 h after morning ended, 1.1 h before afternoon
        (11.1, "afternoon"),
        (20.9, "afternoon"),  # gap 20–22 h
        (21.1, "night"),
        (24.0 + 1.0, "night"),  # reduced modulo a day
        (-1.0, "night"),
    ],
)
def test_selection_by_time_of_day_across_midnight_and_gaps(hour, expected):
    assert select_policy(WINDOWS, hour * H).name == expected


def test_overlaps_go_to_the_most_recently_opened_window_and_ties_to_the_first_listed():
    all_day = Named("all_day", "time_of_day", 0.0, 0.0)
    windows = [all_day, *WINDOWS]
    assert select_policy(windows, 5 * H).name == "morning"  # opened 04:00, after 00:00
    assert select_policy(windows, 23 * H).name == "night"  # opened 22:00
    assert select_policy(windows, 1 * H).name == "all_day"  # opened 00:00, after 22:00
    assert select_policy(windows, 11 * H).name == "all_day"  # no gap any more
    twin = Named("twin", "time_of_day", 4 * H, 10 * H)
    assert select_policy([*WINDOWS, twin], 5 * H).name == "morning"


def test_selection_by_tidal_phase_ignores_time_of_day_windows():
    assert select_policy(WINDOWS, 100.0, "tidal_phase").name == "spring"
    assert select_policy(WINDOWS, 10.0, "tidal_phase").name == "spring"  # the only one


@pytest.mark.parametrize(
    ("policies", "value", "kind", "message"),
    [
        (WINDOWS[:3], 100.0, "tidal_phase", "none of the 3"),
        ([], 0.0, "time_of_day", "none of the 0"),
        (WINDOWS, math.nan, "time_of_day", "finite"),
        (WINDOWS, 0.0, "moon", "kind"),
    ],
)
def test_selection_rejects_what_it_cannot_decide(policies, value, kind, message):
    with pytest.raises(InvalidInput, match=message):
        select_policy(policies, value, kind)


def test_seconds_of_day_from_unix_time():
    t = datetime(2026, 5, 17, 23, 59, 30, tzinfo=UTC).timestamp()
    assert seconds_of_day(t) == 86370.0


# UTM projection of GPS fixes -------------------------------------------------------------


@pytest.mark.parametrize("epsg", [32610, 32633, 32601, 32660, 32755, 32719])
def test_utm_forward_matches_pyproj_well_below_a_decimetre(epsg):
    rng = np.random.default_rng(epsg)
    zone, north = epsg % 100, epsg < 32700
    lon = (6 * zone - 183) + rng.uniform(-4.0, 4.0, 300)  # a degree past the zone edges
    lat = rng.uniform(0.0, 84.0, 300) if north else rng.uniform(-80.0, 0.0, 300)
    X, Y = pyproj.Transformer.from_crs(4326, epsg, always_xy=True).transform(lon, lat)
    factors = pyproj.Proj(f"EPSG:{epsg}").get_factors(lon, lat)
    for k in range(len(lon)):
        x, y = utm_forward(lon[k], lat[k], epsg)
        assert abs(x - X[k]) < 1e-3 and abs(y - Y[k]) < 1e-3  # 1 mm; the need is 0.1 m
        gamma = meridian_convergence(lon[k], lat[k], epsg)
        assert gamma == pytest.approx(factors.meridian_convergence[k], abs=1e-7)


def test_true_bearing_of_a_grid_heading_matches_a_geodesic():
    geod = pyproj.Geod(ellps="WGS84")
    to_utm = pyproj.Transformer.from_crs(4326, EPSG, always_xy=True)
    for lon, lat, bearing in [(-121.58, 38.03, 0.0), (-120.2, 38.0, 45.0), (-125.9, 60.0, 250.0)]:
        lon2, lat2, _ = geod.fwd(lon, lat, bearing, 5.0)
        (x1, x2), (y1, y2) = to_utm.transform([lon, lon2], [lat, lat2])
        h = np.hypot(x2 - x1, y2 - y1)
        got = grid_to_true_bearing((x2 - x1) / h, (y2 - y1) / h, lon, lat, EPSG)
        assert (got - bearing + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-3)


def test_utm_rejects_other_crs_and_poles_and_passes_nan_through():
    with pytest.raises(InvalidInput, match="UTM"):
        utm_forward(-121.0, 38.0, 3857)
    with pytest.raises(InvalidInput, match="latitude"):
        utm_forward(-121.0, 90.0, EPSG)
    assert all(math.isnan(v) for v in utm_forward(math.nan, 38.0, EPSG))


# Hostile files: both decoders reject them the same way -----------------------------------


def section_offsets(data):
    offsets, offset = [], HEADER_SIZE
    while offset < len(data):
        offsets.append(offset)
        (stored,) = struct.unpack_from("<I", data, offset + 12)
        offset += SECTION_HEADER_SIZE + stored
    return offsets


def patch_header(data, offset, fmt, *values):
    """Overwrite header bytes and re-sign the header, as a hostile encoder would."""
    out = bytearray(data)
    struct.pack_into(fmt, out, offset, *values)
    struct.pack_into("<I", out, HEADER_SIZE - 4, zlib.crc32(out[: HEADER_SIZE - 4]))
    return bytes(out)


def patch_section(data, index, offset_in_header, fmt, *values):
    """Overwrite a section header field and re-sign the section."""
    out = bytearray(data)
    start = section_offsets(data)[index]
    struct.pack_into(fmt, out, start + offset_in_header, *values)
    (stored,) = struct.unpack_from("<I", out, start + 12)
    body = out[start + SECTION_HEADER_SIZE : start + SECTION_HEADER_SIZE + stored]
    struct.pack_into("<I", out, start + 16, zlib.crc32(body, zlib.crc32(out[start : start + 16])))
    return bytes(out)


@pytest.fixture(scope="module")
def small_file():
    return encode(sample_policy(1, 9, 7))


@pytest.fixture(params=sorted(DECODERS), ids=str)
def decoder(request):
    return DECODERS[request.param]


def test_every_single_byte_corruption_is_caught(small_file, decoder):
    rng = np.random.default_rng(9)
    for position in range(len(small_file)):
        corrupt = bytearray(small_file)
        corrupt[position] ^= int(rng.integers(1, 256))
        with pytest.raises(PolicyFormatError):
            decoder(bytes(corrupt))


def test_truncation_anywhere_is_reported_as_truncation(small_file, decoder):
    boundaries = {HEADER_SIZE, *section_offsets(small_file)}
    cuts = sorted({b + d for b in boundaries for d in (-1, 0, 1, SECTION_HEADER_SIZE)} | set(
        range(0, len(small_file), 7)
    ))  # fmt: skip
    for cut in (c for c in cuts if 0 <= c < len(small_file)):
        with pytest.raises(PolicyFormatError, match="truncated"):
            decoder(small_file[:cut])


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (lambda d: b"PK\x03\x04" + d[4:], "not a driftnav policy file"),
        (lambda d: d[:4] + struct.pack("<H", 2) + d[6:], "version 2 is not supported"),
        (lambda d: d[:4] + struct.pack("<H", 0) + d[6:], "version 0 is not supported"),
        (lambda d: d[:6] + struct.pack("<H", 300) + d[8:], "header size 300"),
        (lambda d: d + b"\0", "1 bytes of trailing data"),
        (lambda d: d + d, "trailing data"),
        (lambda d: patch_header(d, 12, "<HH", 31623, 31623), f"limit of {MAX_CELLS}"),
        (lambda d: patch_header(d, 12, "<HH", 65535, 65535), "exceeds"),
        (lambda d: patch_header(d, 12, "<HH", 1, 63), "nx must be"),
        (lambda d: patch_header(d, 8, "<I", 4326), "UTM"),
        (lambda d: patch_header(d, 72, "<d", 5.0), "b_max"),
        (lambda d: patch_header(d, 32, "<d", math.nan), "dx"),
        (lambda d: patch_header(d, 96, "<d", 90000.0), "validity end"),
        (lambda d: patch_header(d, 104, "<q", 2**62), "creation time"),
        (lambda d: patch_header(d, 112, "<B", 7), "validity kind"),
        (lambda d: patch_header(d, 113, "<B", 1), "reserved"),
        (lambda d: patch_header(d, 114, "<H", 5), "lists 5 sections"),
        (lambda d: patch_header(d, 116, "<3s", b"a\0b"), "after its NUL"),
        (lambda d: patch_header(d, 180, "<2s", b"\xff\xfe"), "UTF-8"),
        (lambda d: patch_section(d, 0, 0, "<4s", b"VCTR"), "expected b'VSHR'"),
        (lambda d: patch_section(d, 2, 4, "<B", 0x83), "unknown flags"),
        (lambda d: patch_section(d, 2, 4, "<B", 0x03), "unknown flags"),  # delta on headings
        (lambda d: patch_section(d, 3, 5, "<B", 1), "reserved"),
        (lambda d: patch_section(d, 1, 8, "<I", 2**32 - 1), "raw length"),
        (lambda d: patch_section(d, 1, 12, "<I", 2**32 - 1), "truncated"),
        (lambda d: patch_section(d, 0, 4, "<B", 0), "payload is"),  # zlib stream read raw
    ],
    ids=lambda v: v if isinstance(v, str) else "",
)
def test_malformed_headers_and_sections_are_named(small_file, decoder, tamper, message):
    with pytest.raises(PolicyFormatError, match=message):
        decoder(tamper(small_file))


def forged(**payloads):
    """A correctly signed file whose payloads are chosen by the test."""
    meta = meta_for(3, 3)
    fields = dict(
        v_shore=array("H", [10] * 9),
        v_center=array("H", [TIME_INF] * 9),
        heading=bytes([127, 0] * 9),
        safe=b"\x01\x00",
    )
    fields.update(payloads)
    return build(meta, **fields)


@pytest.mark.parametrize(
    ("payloads", "message"),
    [
        (dict(heading=bytes([127, 0] * 8 + [0x80, 5])), "neither a direction"),
        (dict(heading=bytes([127, 0] * 4 + [0, 0] + [127, 0] * 4)), r"row 1, col 1 holds \(0, 0\)"),
        (dict(safe=b"\x01\x02"), "padding bits"),
    ],
)
def test_inconsistent_payloads_are_rejected(decoder, payloads, message):
    with pytest.raises(PolicyFormatError, match=message):
        decoder(forged(**payloads))


def test_a_zlib_bomb_is_not_inflated_past_the_grid(decoder):
    data = bytearray(forged())
    start = section_offsets(bytes(data))[0]
    bomb = zlib.compress(bytes(50_000_000), 9)
    head = struct.pack("<4sB3sII", b"VSHR", 1, bytes(3), 18, len(bomb))
    old_stored = struct.unpack_from("<I", data, start + 12)[0]
    section = head + struct.pack("<I", zlib.crc32(bomb, zlib.crc32(head))) + bomb
    data[start : start + SECTION_HEADER_SIZE + old_stored] = section
    tracemalloc.start()
    with pytest.raises(PolicyFormatError, match="does not end"):
        decoder(bytes(data))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 10_000_000


def test_an_oversized_claim_is_rejected_before_allocating(small_file, decoder):
    hostile = patch_header(small_file, 12, "<HH", 40000, 40000)  # 1.6·10⁹ cells
    tracemalloc.start()
    with pytest.raises(PolicyFormatError, match="exceeds"):
        decoder(hostile)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 1_000_000


def test_non_bytes_are_rejected(decoder):
    with pytest.raises(PolicyFormatError, match="bytes"):
        decoder("DNPF")
