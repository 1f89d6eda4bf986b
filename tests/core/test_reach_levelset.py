"""The level-set MTTR solver against exact solutions (app/core/reach/levelset.py).

References: the exact MTTR to a disk in a uniform current (``analytic.py``, itself checked
against a sweep over headings), the still-water shortest path around a wall through a gap, and
the solver's own unclipped, single-threaded and long-horizon runs. Grids are 61²–161² so the
file runs in seconds once the kernel is compiled (cached after the first run).
"""

import itertools
import math

import numba
import numpy as np
import pytest
from scipy import ndimage

from app.core.errors import InvalidInput
from app.core.reach import ReachProblem, levelset, min_time_to_reach
from app.core.reach.analytic import DiskCase, disk_case, disk_time_uniform_current, rectangle_sdf


def solve(case: DiskCase, scheme: str = "weno5", **options) -> np.ndarray:
    return min_time_to_reach(
        case.target_sdf,
        case.u,
        case.v,
        case.speed,
        case.dx,
        method="levelset",
        scheme=scheme,
        **options,
    )


def boundary_band(reach: np.ndarray, cells: int = 2) -> np.ndarray:
    """Cells within ``cells`` of the exact reachable set's boundary (excluded from checks)."""
    window = np.ones((2 * cells + 1,) * 2, dtype=bool)
    return ndimage.binary_dilation(reach, window) & ndimage.binary_dilation(~reach, window)


def time_errors(T: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """|T − exact| (s) where both are finite and outside the target."""
    both = np.isfinite(T) & np.isfinite(exact) & (exact > 0)
    return np.abs(T[both] - exact[both])


# (case, scheme): (mean, max) error bounds in seconds at 121² (8.3 m cells, s = 1 m/s); the
# max is taken outside a 2-cell band around the reachable boundary. Measured: WENO5 0.008 /
# 0.07, 0.008 / 0.08, 0.031 / 0.15; first order 7.2 / 13, 11.8 / 31, 9.4 / 58.
TOLERANCES = {
    ("still", "weno5"): (0.02, 0.2),
    ("weak", "weno5"): (0.02, 0.2),
    ("strong", "weno5"): (0.08, 0.5),
    ("still", "first"): (10.0, 20.0),
    ("weak", "first"): (16.0, 45.0),
    ("strong", "first"): (14.0, 90.0),
}


@pytest.mark.parametrize(("name", "scheme"), list(TOLERANCES))
def test_disk_in_uniform_current_matches_exact(name, scheme):
    case = disk_case(name, 121)
    T = solve(case, scheme)
    reach, got = np.isfinite(case.exact), np.isfinite(T)
    clear = ~boundary_band(reach)
    assert not np.any(clear & (reach != got)), "reachability wrong outside the boundary band"
    mean_tol, max_tol = TOLERANCES[name, scheme]
    assert time_errors(T, case.exact).mean() <= mean_tol
    assert time_errors(np.where(clear, T, np.inf), case.exact).max() <= max_tol
    assert np.all(T[case.target_sdf <= 0] == 0.0)


def test_strong_current_reaches_only_the_upstream_cone():
    case = disk_case("strong", 121)
    T = solve(case)
    clear = ~boundary_band(np.isfinite(case.exact))
    unreachable = clear & ~np.isfinite(case.exact)
    assert unreachable.sum() > case.n**2 // 2  # most of the grid: downstream and the flanks
    assert np.all(np.isinf(T[unreachable]))
    assert np.all(np.isfinite(T[clear & (case.x < 400) & (np.abs(case.y - 500) < 40)]))


def test_stopping_when_the_front_stalls_loses_no_crossing(monkeypatch):
    """Without a horizon the strong-current run stops once its cone is full; running on to
    3000 s (about five times the largest MTTR) must not reach a single further cell."""
    case = disk_case("strong", 81)
    stopped = solve(case)
    monkeypatch.setattr(levelset, "STALL_STEPS", 10**9)
    long = solve(case, horizon=3000.0)
    np.testing.assert_array_equal(stopped, long)


def test_anisotropic_cells_and_oblique_current():
    dx, dy = 5.0, 8.0
    x, y = np.meshgrid(np.arange(161) * dx, np.arange(101) * dy)
    centre, radius = (400.0, 400.0), 40.0
    sdf = np.hypot(x - centre[0], y - centre[1]) - radius
    for current, mean_tol in [((0.3, -0.2), 0.02), ((0.9, 0.9), 0.06)]:  # |w| < s, |w| > s
        exact = disk_time_uniform_current(x, y, centre, radius, 1.0, current)
        u, v = np.full(x.shape, current[0]), np.full(x.shape, current[1])
        T = min_time_to_reach(sdf, u, v, 1.0, (dx, dy), method="levelset")
        reach = np.isfinite(exact)
        assert not np.any(~boundary_band(reach) & (reach != np.isfinite(T)))
        assert time_errors(T, exact).mean() <= mean_tol


def test_signed_distance_is_far_more_accurate_than_the_papers_indicator():
    """The paper's ±1 initial data (eq. 10) places the boundary only to within a cell."""
    case = disk_case("still", 101)
    sdf_error = time_errors(solve(case), case.exact).mean()
    indicator = np.where(case.target_sdf <= 0, -1.0, 1.0)
    T = min_time_to_reach(indicator, case.u, case.v, 1.0, case.dx, method="levelset")
    indicator_error = time_errors(T, case.exact).mean()
    assert indicator_error > 100 * sdf_error  # measured ≈ 390×


@pytest.mark.parametrize("name", ["still", "strong"])
def test_narrow_band_clipping_barely_moves_the_result(name):
    """Clipping to ±β is exact for the PDE; for the scheme the change is far below its own
    error and, in still water, shrinks geometrically as the band widens. In the strong
    current the band also leaves out the slowest creeps along the cone's flanks (see the
    kernel), a change that does not depend on β and stays far below the scheme's error."""
    case = disk_case(name, 101)
    problem = ReachProblem.build(case.target_sdf, case.u, case.v, 1.0, case.dx)
    full = levelset.solve(problem, band=math.inf)
    scheme_error = time_errors(full, case.exact).mean()
    change = {}
    for band in (12.0, 18.0):
        T = levelset.solve(problem, band=band)
        np.testing.assert_array_equal(np.isfinite(T), np.isfinite(full))
        change[band] = time_errors(T, full).mean()
    assert change[12.0] < 0.1 * scheme_error  # measured 0.050 (still), 0.014 (strong)
    if name == "still":
        # measured 0.11; 4.0 where the clip's upper tail lists no neighbour (see the kernel)
        assert change[18.0] < 0.3 * change[12.0]


def test_result_does_not_depend_on_the_thread_count():
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has a single thread here")
    case = disk_case("weak", 81)
    saved = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = solve(case)
        numba.set_num_threads(2)
        two = solve(case)
    finally:
        numba.set_num_threads(saved)
    np.testing.assert_array_equal(one, two)


def test_weno5_converges_much_faster_than_first_order():
    coarse, fine = disk_case("weak", 61), disk_case("weak", 121)
    ratios = {
        scheme: time_errors(solve(coarse, scheme), coarse.exact).mean()
        / time_errors(solve(fine, scheme), fine.exact).mean()
        for scheme in ("weno5", "first")
    }
    # Halving the cells: WENO5 error falls ~20× (measured 24), first order ~3× (measured 3.1).
    assert ratios["weno5"] > 8.0
    assert 1.5 < ratios["first"] < 5.0


@pytest.mark.parametrize(("scheme", "slack_cells"), [("weno5", 2.0), ("first", 6.0)])
def test_wall_with_a_gap_forces_the_detour_round_its_corner(scheme, slack_cells):
    """Still water, target below a 20 m wall (y ∈ [490, 510]) with a gap at x ∈ [650, 750].
    From the upper left the shortest path bends round the gap's left edge: to the corner
    (650, 510), down its 20 m side to (650, 490), then straight to the disk."""
    n = 161
    dx = 1000.0 / (n - 1)
    x, y = np.meshgrid(np.linspace(0, 1000, n), np.linspace(0, 1000, n))
    centre, radius = np.array([500.0, 250.0]), 50.0
    target = np.hypot(x - centre[0], y - centre[1]) - radius
    wall = np.minimum(
        rectangle_sdf(x, y, -100, 650, 490, 510), rectangle_sdf(x, y, 750, 1100, 490, 510)
    )
    still = np.zeros((n, n))
    T = min_time_to_reach(
        target, still, still, 1.0, dx, obstacle=wall, method="levelset", scheme=scheme
    )
    assert np.all(np.isinf(T[wall <= 0]))
    upper_left = (x < 550) & (y > 600)
    corner = np.hypot(x - 650, y - 510) + 20.0 + np.hypot(650 - centre[0], 490 - centre[1])
    detour = corner - radius
    excess = T[upper_left] - detour[upper_left]
    # The level set rounds the convex corners about a cell late (first order in dx there).
    assert excess.min() >= 0.0
    assert excess.max() <= slack_cells * dx
    straight = np.hypot(x - centre[0], y - centre[1]) - radius
    assert np.all(T[upper_left] > straight[upper_left] + 50.0)  # nothing went through
    below = (y < 470) & (target > 0)
    tol = 0.1 if scheme == "weno5" else 2 * dx
    assert time_errors(T[below], straight[below]).max() <= tol


def test_horizon_truncates_without_changing_earlier_times():
    case = disk_case("weak", 81)
    full = solve(case)
    horizon = 300.0
    cut = solve(case, horizon=horizon)
    assert np.all(cut[np.isfinite(cut)] <= horizon)
    assert np.all(np.isinf(cut[full > horizon]))
    early = full < horizon - 10.0  # well before the last, shortened step
    np.testing.assert_array_equal(cut[early], full[early])
    assert np.all(np.isfinite(cut[full <= horizon]))


@pytest.mark.parametrize("horizon", [None, 400.0])
def test_progress_is_reported_monotonically_up_to_one(horizon):
    seen: list[float] = []
    solve(disk_case("still", 81), horizon=horizon, progress=seen.append)
    assert len(seen) >= 4
    assert all(0.0 <= f <= 1.0 for f in seen)
    assert all(a <= b for a, b in itertools.pairwise(seen))
    assert seen[-1] == 1.0


def test_unknown_scheme_is_rejected():
    case = disk_case("still", 21)
    with pytest.raises(InvalidInput, match="scheme"):
        solve(case, scheme="weno3")
    problem = ReachProblem.build(case.target_sdf, case.u, case.v, 1.0, case.dx)
    with pytest.raises(InvalidInput, match="scheme"):
        levelset.solve(problem, scheme="WENO5")


@pytest.mark.parametrize("band", [2.0, -1.0, math.nan, "wide", None])
def test_bad_band_is_rejected(band):
    case = disk_case("still", 21)
    problem = ReachProblem.build(case.target_sdf, case.u, case.v, 1.0, case.dx)
    with pytest.raises(InvalidInput, match="band"):
        levelset.solve(problem, band=band)


class TooManyReports(Exception):
    pass


def test_a_rotating_plateau_does_not_keep_the_run_going():
    """Solid-body rotation about a disk target, no horizon: the reached set soon settles at the
    disk's deepest value, −40 m, and the run must then stop. The scheme's undershoots there had
    sunk the plateau by creeps just above the stall rate, which kept the run going for as long
    as it was let (with tiles of 4 × 16 cells; 22 reports of 16 steps end it now). Past 400
    reports the test stops the run and fails instead of hanging."""
    n, size, r0, speed = 81, 800.0, 40.0, 0.5
    coords = np.linspace(0.0, size, n)
    x, y = np.meshgrid(coords, coords)
    omega = 2.0 * speed / 400.0
    u, v = -omega * (y - size / 2), omega * (x - size / 2)
    r = np.hypot(x - size / 2, y - size / 2)
    reports = 0

    def count(fraction):
        nonlocal reports
        reports += 1
        if reports > 400:
            raise TooManyReports

    T = min_time_to_reach(r - r0, u, v, speed, coords[1] - coords[0], progress=count)
    inner = r < size / 2 - 20.0  # circles the water follows without leaving the grid
    np.testing.assert_allclose(T[inner], np.maximum(r[inner] - r0, 0.0) / speed, atol=5.0)


def test_degenerate_problems_finish():
    n = 31
    still = np.zeros((n, n))
    everything = np.ones((n, n), dtype=bool)
    np.testing.assert_array_equal(
        min_time_to_reach(everything, still, still, 1.0, 10.0, method="levelset"), 0.0
    )
    # Walled in: the target cell's neighbours are all obstacle.
    target = np.zeros((n, n), dtype=bool)
    target[15, 15] = True
    obstacle = ndimage.binary_dilation(target, iterations=2) & ~target
    T = min_time_to_reach(target, still, still, 1.0, 10.0, obstacle=obstacle, method="levelset")
    assert T[15, 15] == 0.0
    assert np.all(np.isinf(T[~target]))


def test_current_a_million_times_the_speed():
    """A hostile current: steps shrink with the CFL limit, only a strip upstream of the
    target, swept into it, is reachable, and the run still ends."""
    case = DiskCase(41, (1e6, 0.0))
    T = solve(case)
    reach = np.isfinite(case.exact)
    assert not np.any(~boundary_band(reach) & (reach != np.isfinite(T)))
    assert np.all(T[np.isfinite(T)] < 1e-3)
