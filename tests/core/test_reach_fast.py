"""The fast MTTR solver against exact solutions: disk in uniform current, detours, obstacles."""

import itertools

import numpy as np
import pytest
from scipy import ndimage

from app.core.reach import ReachProblem, fast
from app.core.reach import min_time_to_reach as _min_time_to_reach
from app.core.reach.analytic import DiskCase, disk_case, disk_time_uniform_current


def min_time_to_reach(*args, **kw) -> np.ndarray:
    """The fast solver (the default method is the level-set one)."""
    return _min_time_to_reach(*args, method="fast", **kw)


def _fast(case: DiskCase, **kw) -> np.ndarray:
    return min_time_to_reach(case.target_sdf, case.u, case.v, case.speed, case.dx, **kw)


def _band(reach: np.ndarray, cells: int) -> np.ndarray:
    """Cells with a cell of the other reachability within ``cells`` (Chebyshev)."""
    window = np.ones((2 * cells + 1,) * 2, dtype=bool)
    return ndimage.binary_dilation(reach, window) & ndimage.binary_dilation(~reach, window)


def _mean_error_pct(T: np.ndarray, exact: np.ndarray) -> float:
    both = np.isfinite(T) & np.isfinite(exact) & (exact > 0)
    return 100 * np.abs(T[both] - exact[both]).sum() / exact[both].sum()


# Measured at 201²: mean error 0.17 / 0.18 / 1.8 % of V, max 1.1 / 1.8 / 16 s (strong: more
# than four cells from the edge of the reachable cone; 23 s inside that band).
@pytest.mark.parametrize(
    ("name", "mean_pct", "max_s"), [("still", 0.25, 1.6), ("weak", 0.25, 2.5), ("strong", 2.5, 22)]
)
def test_disk_cases_match_exact_solution(name: str, mean_pct: float, max_s: float) -> None:
    case = disk_case(name, 201)
    T = _fast(case)
    exact = case.exact
    reach = np.isfinite(exact)
    assert not np.isnan(T).any()
    assert _mean_error_pct(T, exact) < mean_pct
    away = reach & ~_band(reach, 4)
    assert np.abs(T[away] - exact[away]).max() < max_s
    clear = ~_band(reach, 2)
    assert np.array_equal(np.isfinite(T)[clear], reach[clear])  # no misclassified cell
    assert np.all(T[case.target_sdf <= 0] == 0.0)


@pytest.mark.parametrize("name", ["still", "weak", "strong"])
def test_errs_upward(name: str) -> None:
    """An upper bound of the exact time (convex V), outside four cells of a cone edge."""
    case = disk_case(name, 201)
    T = _fast(case)
    reach = np.isfinite(case.exact)
    check = reach & ~_band(reach, 4)
    assert np.all(T[check] >= case.exact[check] * (1 - 1e-9) - 1e-9)
    assert (T[check] - case.exact[check]).mean() > 0  # and not by accident


@pytest.mark.parametrize("current", [(0.0, 0.0), (0.4, 0.2)])
def test_ridge_between_two_targets_errs_down_by_little(current: tuple[float, float]) -> None:
    """Where paths to two targets meet, V is concave and may be undershot, but barely."""
    n, radius = 201, 40.0
    h = 1000.0 / (n - 1)
    x, y = np.meshgrid(np.arange(n) * h, np.arange(n) * h)
    a, b = (303.3, 417.1), (688.2, 604.9)
    sdf = np.minimum(np.hypot(x - a[0], y - a[1]), np.hypot(x - b[0], y - b[1])) - radius
    u, v = np.full((n, n), current[0]), np.full((n, n), current[1])
    T = min_time_to_reach(sdf, u, v, 1.0, h)
    exact = np.minimum(
        disk_time_uniform_current(x, y, a, radius, 1.0, current),
        disk_time_uniform_current(x, y, b, radius, 1.0, current),
    )
    assert np.all(T >= exact - 0.1 * h)  # a tenth of a cell-crossing time at speed 1
    assert _mean_error_pct(T, exact) < 0.5


@pytest.mark.parametrize("name", ["still", "weak", "strong"])
def test_error_decreases_at_first_order(name: str) -> None:
    errors = [
        _mean_error_pct(_fast(disk_case(name, n)), disk_case(name, n).exact)
        for n in (101, 201, 401)
    ]
    assert errors[0] / errors[1] > 1.6
    assert errors[1] / errors[2] > 1.6


@pytest.mark.parametrize(("speed", "angle"), [(1.5, 37.0), (1.05, 20.0), (2.5, 10.0)])
def test_oblique_strong_current_cone(speed: float, angle: float) -> None:
    """Where the current beats the vehicle, only the upstream cone is reachable, cleanly."""
    a = np.radians(angle)
    case = DiskCase(201, (speed * np.cos(a), speed * np.sin(a)))
    T = _fast(case)
    reach = np.isfinite(case.exact)
    clear = ~_band(reach, 2)
    assert np.array_equal(np.isfinite(T)[clear], reach[clear])
    assert not np.isnan(T).any()
    assert np.all(T[np.isfinite(T)] < 10 * np.nanmax(np.where(reach, case.exact, np.nan)))
    assert _mean_error_pct(T, case.exact) < 2.5


def test_anisotropic_spacing() -> None:
    nx, ny, dx, dy = 201, 101, 5.0, 10.0
    x, y = np.meshgrid(np.arange(nx) * dx, np.arange(ny) * dy)
    sdf = np.hypot(x - 500, y - 500) - 50
    u = np.full((ny, nx), 0.3)
    v = np.full((ny, nx), -0.2)
    T = min_time_to_reach(sdf, u, v, 1.0, (dx, dy))
    exact = disk_time_uniform_current(x, y, (500, 500), 50, 1.0, (0.3, -0.2))
    assert _mean_error_pct(T, exact) < 0.5
    assert np.all(T >= exact * (1 - 1e-9) - 1e-9)


def test_mask_target_is_within_half_a_cell() -> None:
    case = disk_case("still", 201)
    T = min_time_to_reach(case.target_sdf <= 0, case.u, case.v, case.speed, case.dx)
    outside = case.exact > 0
    assert np.abs(T[outside] - case.exact[outside]).mean() < 0.5 * case.dx / case.speed


def _wall_with_gap(n: int = 201):
    """Still water, a one-cell wall across the domain at y = 500 m with a gap in the middle."""
    h = 1000.0 / (n - 1)
    x, y = np.meshgrid(np.arange(n) * h, np.arange(n) * h)
    centre, radius = (500.0, 800.0), 50.0
    sdf = np.hypot(x - centre[0], y - centre[1]) - radius
    wall = np.zeros((n, n), dtype=bool)
    row = n // 2
    gap = (x[row] > 440) & (x[row] < 560)
    wall[row, ~gap] = True
    return x, y, h, sdf, wall, centre, radius


def test_wall_with_gap_forces_the_detour() -> None:
    """Below the wall the time is the taut string through the gap, around the wall end."""
    x, y, h, sdf, wall, (cx, cy), radius = _wall_with_gap()
    zero = np.zeros_like(x)
    T = min_time_to_reach(sdf, zero, zero, 1.0, h, obstacle=wall)
    row = wall.shape[0] // 2
    cols = np.flatnonzero(~wall[row])
    # The obstacle cells are squares; a path wraps the two corners of the wall end's face.
    left, right = x[row, cols[0]] - h / 2, x[row, cols[-1]] + h / 2
    y0, y1 = y[row, 0] - h / 2, y[row, 0] + h / 2

    def via(gx: float) -> np.ndarray:
        return np.hypot(x - gx, y - y0) + (y1 - y0) + np.hypot(cx - gx, cy - y1) - radius

    straight = np.maximum(sdf, 0.0)
    # Visible through the gap: the straight line crosses the wall row inside the gap.
    south = y < y0 - h
    xc = x + (y1 - y) / np.where(south, cy - y, 1.0) * (cx - x)
    visible = (xc > left) & (xc < right)
    exact = np.where(visible, straight, np.where(xc <= left, via(left), via(right)))
    below = south & ~visible
    assert np.all(T[below] >= exact[below] * (1 - 1e-9))
    rel = (T[below] - exact[below]) / exact[below]
    assert rel.mean() < 0.005
    assert rel.max() < 0.02
    assert np.all(T[below] > straight[below] + 1.0)  # the wall is not crossed
    assert np.all(np.isinf(T[wall]))


def test_no_corner_cutting_through_a_diagonal_obstacle_line() -> None:
    n = 81
    h = 10.0
    x, y = np.meshgrid(np.arange(n) * h, np.arange(n) * h)
    rows, cols = np.indices((n, n))
    line = rows == cols  # cells touching only at their corners
    sdf = np.hypot(x - 600, y - 200) - 30  # below the diagonal (col > row)
    zero = np.zeros((n, n))
    T = min_time_to_reach(sdf, zero, zero, 1.0, h, obstacle=line)
    assert np.all(np.isfinite(T[cols > rows]))
    assert np.all(np.isinf(T[cols <= rows]))


def test_enclosed_pocket_is_cleanly_unreachable() -> None:
    case = disk_case("weak", 101)
    ring = np.zeros(case.u.shape, dtype=bool)
    ring[10:20, 10:20] = True
    ring[12:18, 12:18] = False
    T = _fast(case, obstacle=ring)
    assert np.all(np.isinf(T[ring]))
    assert np.all(np.isinf(T[12:18, 12:18]))
    outside = ~ring
    outside[12:18, 12:18] = False
    assert np.all(np.isfinite(T[outside]))


def test_horizon_cuts_only_later_times() -> None:
    case = disk_case("weak", 201)
    full = _fast(case)
    horizon = 150.0
    T = _fast(case, horizon=horizon)
    assert np.all(T[np.isfinite(T)] <= horizon)
    assert np.all(np.isinf(T[full > horizon]))
    early = full <= horizon
    np.testing.assert_array_equal(T[early], full[early])


@pytest.mark.parametrize("name", ["still", "strong"])
def test_progress_is_monotone_and_completes(name: str) -> None:
    case = disk_case(name, 201)
    problem = ReachProblem.build(case.target_sdf, case.u, case.v, case.speed, case.dx)
    seen: list[float] = []
    fast.solve(problem, progress=seen.append)
    assert len(seen) >= 5
    assert all(0.0 <= f <= 1.0 for f in seen)
    assert all(a <= b for a, b in itertools.pairwise(seen))
    assert seen[-2] > 0.9  # the last report of the marching itself, before the final 1.0
    assert seen[-1] == 1.0


def test_all_target_and_target_at_the_edge() -> None:
    zero = np.zeros((5, 7))
    assert np.all(min_time_to_reach(np.ones((5, 7), bool), zero, zero, 1.0, 1.0) == 0.0)
    target = np.zeros((5, 7), bool)
    target[:, 0] = True  # a mask's boundary lies half a cell beyond its cells
    T = min_time_to_reach(target, zero, zero, 2.0, 1.0)
    np.testing.assert_allclose(T[2, 1:], (np.arange(1, 7) - 0.5) / 2.0)


@pytest.mark.parametrize("current", [(0.4, 0.1), (1.6, -0.3)])
def test_infinite_signed_distances_stay_safe(current: tuple[float, float]) -> None:
    """An SDF clipped to ±inf away from the boundary gives no NaN and no time below exact."""
    case = DiskCase(101, current)
    sdf = case.target_sdf.copy()
    sdf[sdf < -20] = -np.inf
    sdf[sdf > 300] = np.inf
    T = min_time_to_reach(sdf, case.u, case.v, case.speed, case.dx)
    assert not np.isnan(T).any()
    reach = np.isfinite(case.exact)
    near = np.isfinite(sdf) & reach & ~_band(reach, 4) & (case.exact > 0)
    assert np.all(T[near] >= case.exact[near] * (1 - 1e-9))


def test_extreme_current_gives_clean_infinities() -> None:
    case = DiskCase(101, (1e6, 0.0))
    T = _fast(case)
    assert not np.isnan(T).any()
    finite = np.isfinite(T) & (case.target_sdf > 0)
    assert np.all(np.isfinite(case.exact[finite]))  # only cells that drift into the target


def test_scheme_is_refused_for_the_fast_method() -> None:
    case = disk_case("still", 11)
    with pytest.raises(ValueError, match="scheme"):
        _fast(case, scheme="weno5")


@pytest.mark.parametrize("k", [1.1, 1.4])
def test_shear_stronger_than_the_vehicle_in_part_of_the_domain(k: float) -> None:
    """``u = k·s·y/L``: fast water (``u > s``) escapes downward into slow water, where the
    target is, if it can before drifting out of the grid. The least drift to reach the line
    ``u = s`` from height ``y`` is ``∫ √((u/s)² − 1) dy`` (heading ``cos φ = s/u`` upstream
    of straight down), so cells with more room than that downstream are reachable and cells
    with less are not; the classification must be right outside two cells of the edge."""
    n, size, speed = 101, 1000.0, 1.0
    h = size / (n - 1)
    x, y = np.meshgrid(np.arange(n) * h, np.arange(n) * h)
    sdf = np.hypot(x - 700, y - 500) - 50
    u = k * speed * y / size
    T = min_time_to_reach(sdf, u, np.zeros_like(u), speed, h)
    q = np.maximum(u / speed, 1.0)
    r = np.sqrt(q * q - 1.0)
    drift = size / k * 0.5 * (q * r - np.log(q + r))
    room = size - x - drift
    assert np.all(np.isfinite(T[room > 2 * h])), "reachable fast-water cells reported inf"
    assert np.all(np.isinf(T[room < -2 * h]))
    assert not np.isnan(T).any()


def test_push_onto_a_bank_with_a_still_band_upstream() -> None:
    """A current along the bank 6.7 times the push, still water in the rows above its inflow
    end (the demo mission's layout). Pushing straight at the bank is optimal everywhere:
    ``T = x / s``, reachable wherever the drift ``|v|·T`` in the current stays on the grid."""
    ny, nx, speed, current = 300, 40, 0.1, 0.67
    h = 4.0
    x, y = np.meshgrid(np.arange(nx) * h - 9.0, np.arange(ny) * h)
    v = np.where(np.arange(ny)[:, None] < ny - 15, -current, 0.0) * np.ones((1, nx))
    T = min_time_to_reach(x, np.zeros_like(x), v, speed, h)
    exact = np.maximum(x, 0.0) / speed
    inside = (y - current * exact) > 2 * h
    assert np.all(np.isfinite(T[inside])), "cells that can be pushed onto the bank marked inf"
    err = np.abs(T - exact)[inside]
    assert err.mean() <= 0.01 * exact[inside].mean()
    assert err.max() <= 2 * h / speed
