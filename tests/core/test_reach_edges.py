"""The level-set solver at the grid edge: a path that leaves the grid never reaches the target.

References: the exact MTTR of uniform currents (straight paths, ``analytic.py``) restricted to
paths that stay inside the grid, which for a convex target inside the (convex) grid are the
straight paths to it; and, on the demo mission, the fast solver, whose paths run between grid
nodes and so never leave the grid. Before the ghost cells held the never-reached level the
solver extrapolated ``φ`` beyond the edge, so a front could come in from outside: all these
tests but the last failed on that code, and all but the demo's with the ghosts at ``+β`` but
their jump left in the edge cells' flux.
"""

import numpy as np
import pytest
from scipy import ndimage

from app.core.mission import Mission
from app.core.reach import ReachProblem, levelset, min_time_to_reach
from app.core.reach.analytic import disk_time_uniform_current
from app.core.scenarios import DEMO

SIZE = 1000.0
N = 121
H = SIZE / (N - 1)


def boundary_band(reach: np.ndarray, cells: int = 2) -> np.ndarray:
    """Cells within ``cells`` of the reachable set's boundary (excluded from the checks)."""
    window = np.ones((2 * cells + 1,) * 2, dtype=bool)
    return ndimage.binary_dilation(reach, window) & ndimage.binary_dilation(~reach, window)


def solve(sdf, u, v, speed, spacing, scheme="weno5"):
    problem = ReachProblem.build(sdf, u, v, speed, spacing)
    return levelset.solve(problem, scheme=scheme)


def square():
    x, y = np.meshgrid(np.linspace(0.0, SIZE, N), np.linspace(0.0, SIZE, N))
    return x, y


def time_to_cut_disk(x, y, centre, radius, speed, current, edge_x, samples=801):
    """Exact MTTR (s) to ``K``, the part of the disk with ``x ≤ edge_x``, in a uniform current.

    ``K`` is convex, so straight paths to it from the grid stay inside the grid. Where the
    free optimum touches the disk at ``x ≤ edge_x`` it is the disk's time; otherwise the best
    point of ``K`` lies on its chord (along the arc the time grows away from the free contact
    point), whose time is the least over ``samples`` points including both ends (spacing
    0.33 m here: the least time is quadratic there, so the sampling error is below 1e-3 s).
    """
    free = disk_time_uniform_current(x, y, centre, radius, speed, current)
    cx, cy = centre
    # Contact point of the free optimum: the disk's point nearest to x + wT.
    t = np.where(np.isfinite(free), free, 0.0)
    mx, my = x + current[0] * t, y + current[1] * t
    contact_x = cx + radius * (mx - cx) / np.maximum(np.hypot(mx - cx, my - cy), 1e-9)
    half = np.sqrt(radius**2 - (edge_x - cx) ** 2)
    chord = np.isfinite(free) & (free > 0) & (contact_x > edge_x)
    best = np.full(int(chord.sum()), np.inf)
    for py in np.linspace(cy - half, cy + half, samples):
        point = disk_time_uniform_current(x[chord], y[chord], (edge_x, py), 0.0, speed, current)
        best = np.minimum(best, point)
    exact = free.copy()
    exact[chord] = best
    return exact


def test_outflow_edge_reaches_only_the_target_inside_the_grid():
    """A current of 1.5 s flows out through the east edge; the disk (radius 200 m, centre
    150 m beyond the edge) shows a 50 m deep cap inside. Its reachable cone is that of the
    cap: the wider cone of the whole disk holds cells whose paths leave the grid first."""
    x, y = square()
    centre, radius, speed, current = (SIZE + 150.0, 500.0), 200.0, 1.0, (1.5, 0.0)
    sdf = np.hypot(x - centre[0], y - centre[1]) - radius
    exact = time_to_cut_disk(x, y, centre, radius, speed, current, SIZE)
    free = disk_time_uniform_current(x, y, centre, radius, speed, current)
    reach = np.isfinite(exact)
    clear = ~boundary_band(reach)
    outside_only = clear & np.isfinite(free) & ~reach
    assert outside_only.sum() > 1000  # measured 1726 cells reach the disk only beyond the edge
    u, v = np.full(x.shape, current[0]), np.zeros(x.shape)
    for scheme in ("weno5", "first"):
        T = solve(sdf, u, v, speed, H, scheme)
        # The old extrapolation reached 1904 cells it should not, both schemes.
        assert not np.any(clear & (np.isfinite(T) != reach)), scheme
    T = solve(sdf, u, v, speed, H)  # WENO5: times
    aims_at_disk = reach & (exact > 0) & (exact == free)
    at_corners = reach & (exact > 0) & ~aims_at_disk & clear
    with np.errstate(invalid="ignore"):  # inf − inf where neither reaches
        late = T - exact
    # Paths to the arc: as accurate as the disk cases (measured mean 0.06 s). Paths to the
    # chord's ends, corners that the edge cuts into the target, arrive late as behind convex
    # obstacle corners (measured 0.6–3.0 s, mean 1.6 s; a cell crossed at |w| + s is 3.3 s):
    # never early, and within one cell crossed at the slowest front speed |w| − s.
    assert np.abs(late[aims_at_disk]).mean() <= 0.1
    assert np.abs(late[at_corners]).mean() <= 2.5
    assert 0.0 <= late[at_corners].min() and late[at_corners].max() <= H / (1.5 - speed)


@pytest.mark.parametrize(
    ("centre", "current"),
    [
        ((500.0, 0.0), (0.0, 0.0)),  # on the south edge
        ((SIZE, 500.0), (0.0, 0.0)),  # on the east edge
        ((0.0, 0.0), (0.0, 0.0)),  # on a corner
        ((500.0, 0.0), (0.5, 0.0)),  # a current along the edge
        ((SIZE, 500.0), (0.0, -0.5)),
    ],
)
def test_target_on_the_edge_is_reached_along_it(centre, current):
    """A disk centred on the edge: the paths to it from the grid stay in the grid (the free
    optimum touches the disk between the start and the centre's line), so the exact time is
    the whole disk's. Cells on the edge are reached along it: no ghost slope may enter the
    flux there (with it, the edge row arrived up to 12 s = 1.4 cell crossings late in still
    water and 65 s in the current along the edge; the old extrapolation 1.6 s / 5.9 s)."""
    x, y = square()
    sdf = np.hypot(x - centre[0], y - centre[1]) - 50.0
    exact = disk_time_uniform_current(x, y, centre, 50.0, 1.0, current)
    u, v = np.full(x.shape, current[0]), np.full(x.shape, current[1])
    reach = np.isfinite(exact)
    clear = ~boundary_band(reach)
    edge = np.ones(x.shape, dtype=bool)
    edge[1:-1, 1:-1] = False
    for scheme in ("weno5", "first"):
        T = solve(sdf, u, v, 1.0, H, scheme)
        assert not np.any(clear & (np.isfinite(T) != reach)), scheme
    T = solve(sdf, u, v, 1.0, H)
    both = reach & np.isfinite(T) & (exact > 0)
    err = np.abs(T - exact)
    # Measured: mean 0.009–0.012 s, on the edge at most 0.024 s.
    assert err[both].mean() <= 0.02
    assert err[both & edge].max() <= 0.1


def channel_case(h=8.0, angle_deg=30.0, current=0.5, push=0.1, half_width=40.0):
    """A straight channel at ``angle_deg`` to the grid's columns whose current leaves through
    the south edge; the banks (``|n| ≥ half_width``) are the target.

    Returns ``(sdf, u, v, push, h, exact)``. The exact MTTR is the least, over the two banks
    and the push's angles, of the straight path's time ``d / (s cos φ)`` (``d`` the distance
    to that bank, ``φ`` the push's angle from the bank's normal) among the paths that end
    inside the grid (4001 angles: the time is an upper bound tight to about 0.03 %).
    """
    x, y = np.meshgrid(np.arange(0.0, 600.0 + h / 2, h), np.arange(0.0, 800.0 + h / 2, h))
    a = np.radians(angle_deg)
    down = np.array([-np.sin(a), -np.cos(a)])  # downstream unit vector
    lateral = np.array([-down[1], down[0]])
    n = (x - 300.0) * lateral[0] + y * lateral[1]  # the axis passes through (300, 0)
    sdf = half_width - np.abs(n)  # distance to the nearer bank, negative on the banks
    exact = np.where(sdf <= 0, 0.0, np.inf)
    for side in (1.0, -1.0):
        d = half_width - side * n
        for phi in np.linspace(-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6, 4001):
            t = d / (push * np.cos(phi))
            heading = np.sin(phi) * down + np.cos(phi) * side * lateral
            end_x = x + t * (current * down[0] + push * heading[0])
            end_y = y + t * (current * down[1] + push * heading[1])
            inside = (end_x >= 0) & (end_x <= 600.0) & (end_y >= 0) & (end_y <= 800.0)
            exact = np.where((sdf > 0) & inside, np.minimum(exact, t), exact)
    u, v = np.full(x.shape, current * down[0]), np.full(x.shape, current * down[1])
    return sdf, u, v, push, h, exact


def test_channel_outflow_near_the_edge_is_unreachable():
    """The demo mission's bank push in miniature: 0.1 m/s across a 0.5 m/s channel that leaves
    through the south edge at 30° to it. Mid-channel cells near the edge drift out before
    any push reaches a bank (the old extrapolation reached 27 of them outside the band)."""
    sdf, u, v, push, h, exact = channel_case()
    reach = np.isfinite(exact)
    clear = ~boundary_band(reach)
    assert np.count_nonzero(clear & ~reach & (sdf > 0)) > 20  # measured 27
    for scheme in ("weno5", "first"):
        T = solve(sdf, u, v, push, h, scheme)
        assert not np.any(clear & (np.isfinite(T) != reach)), scheme
    T = solve(sdf, u, v, push, h)
    both = reach & np.isfinite(T) & (exact > 0) & clear
    assert np.mean(np.abs(T[both] - exact[both]) / exact[both]) <= 0.01  # measured 0.66 %


@pytest.fixture(scope="module")
def demo_shore():
    """The demo's ``V_shore`` (ebb, path choice side) at 8 m by both solvers."""
    mission = Mission.from_scenario(DEMO, resolution=8.0)
    window = mission.window("ebb")
    targets = mission.targets(mission.path_choices["side"], window)
    grid = mission.grid
    solved = {
        method: min_time_to_reach(
            targets.shore_sdf,
            window.u,
            window.v,
            mission.a_push,
            grid.spacing,
            horizon=1200,
            method=method,
        )
        for method in ("fast", "levelset")
    }
    return mission, window, targets, solved


def test_demo_outflow_edge_is_not_reached_from_beyond(demo_shore):
    """Cells on the grid's edge outside the shore whose current carries every push out of the
    grid (its outward part ≥ ``a_push``) have left the reach: no time to the shore. The old
    extrapolation gave 28 of the 30 on the demo's outflow edge one; fast gives none."""
    mission, window, targets, solved = demo_shore
    outward = np.zeros(window.u.shape)
    outward[0], outward[-1] = -window.v[0], window.v[-1]
    outward[:, 0] = np.maximum(outward[:, 0], -window.u[:, 0])
    outward[:, -1] = np.maximum(outward[:, -1], window.u[:, -1])
    leaves = (outward >= mission.a_push) & (targets.shore_sdf > 0)
    assert leaves.sum() >= 20
    assert np.all(np.isinf(solved["fast"][leaves]))
    assert np.all(np.isinf(solved["levelset"][leaves]))


def test_demo_agrees_with_the_fast_solver(demo_shore):
    """Inside the reach, away from a 2-cell band around fast's reachable edge, whatever fast
    reaches the level set reaches too, and where both are finite they agree as fast's
    docstring says (within 1 % near the bank, fast up to 13 % above further out): measured
    median difference 1.1 % (signed −0.02 %), 90 % of the cells within 9.5 %."""
    mission, _, _, solved = demo_shore
    fast, level = solved["fast"], solved["levelset"]
    reach = np.isfinite(fast)
    clear = ~boundary_band(reach) & ~mission.beyond_reach()
    assert not np.any(clear & reach & np.isinf(level))
    both = clear & reach & np.isfinite(level) & (fast > 0)
    relative = np.abs(fast[both] - level[both]) / level[both]
    assert both.sum() > 3000
    assert np.median(relative) <= 0.02
    assert np.percentile(relative, 90) <= 0.13
