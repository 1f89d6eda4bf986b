"""The analytic disk reference itself, checked against an independent computation.

For a uniform current the optimal control is a constant heading, so the exact MTTR is the
smallest time over headings of a straight ground track reaching the disk; we minimise that over
a fine sweep of headings.
"""

import numpy as np
import pytest

from app.core.reach.analytic import disk_case, disk_time_uniform_current


def brute_force_time(x, y, centre, radius, speed, current, headings=20001):
    theta = np.linspace(0, 2 * np.pi, headings, endpoint=False)
    gx = current[0] + speed * np.cos(theta)  # ground velocity for each heading
    gy = current[1] + speed * np.sin(theta)
    dx, dy = centre[0] - x, centre[1] - y
    # First time t with |d - g t| <= R along each straight track.
    a = gx**2 + gy**2
    b = dx * gx + dy * gy
    c = dx**2 + dy**2 - radius**2
    disc = b**2 - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (b - np.sqrt(disc)) / a
    t = np.where((disc >= 0) & (t >= 0), t, np.inf)
    return t.min()


@pytest.mark.parametrize("current", [(0.0, 0.0), (0.5, 0.0), (0.3, -0.4), (1.5, 0.0), (1.0, 0.0)])
def test_matches_brute_force_over_headings(current):
    rng = np.random.default_rng(7)
    pts = rng.uniform(-500, 500, size=(60, 2))
    exact = disk_time_uniform_current(pts[:, 0], pts[:, 1], (0.0, 0.0), 50.0, 1.0, current)
    brute = np.array([brute_force_time(px, py, (0, 0), 50.0, 1.0, current) for px, py in pts])
    finite = np.isfinite(brute)
    assert np.array_equal(np.isfinite(exact), finite)
    # The heading sweep resolves the optimum to ~1e-6 relative.
    np.testing.assert_allclose(exact[finite], brute[finite], rtol=1e-5)


def test_still_water_is_distance_over_speed():
    case = disk_case("still", 41)
    d = np.hypot(case.x - 500, case.y - 500)
    np.testing.assert_allclose(case.exact, np.maximum(d - 50, 0) / 1.0)


def test_strong_current_reaches_only_an_upstream_cone():
    case = disk_case("strong", 101)
    reachable = np.isfinite(case.exact)
    downstream = case.x > 560  # beyond the disk in the direction of the current
    assert not reachable[downstream].any()
    upstream_axis = (np.abs(case.y - 500) < 1) & (case.x < 500)
    assert reachable[upstream_axis].all()
