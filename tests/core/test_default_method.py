"""The default MTTR method (the one every policy uses) against analytic solutions.

Issue 11's bar: zero cells misclassified reachable/unreachable outside a 2-cell band of the
exact reachable boundary, and a mean relative error of at most 2 %, for uniform oblique
currents weaker and stronger than the vehicle, a solid-body vortex with |w| up to twice the
speed, a wall the path must go around, and the disk cases of ``bench/reach.py``. Random rivers
are in ``test_certificate.py`` (there the reference is trajectories, not a formula).
"""

import numpy as np
import pytest
from scipy import ndimage

from app.core.reach import min_time_to_reach
from app.core.reach.analytic import DiskCase, disk_case, rectangle_sdf

BAND_CELLS = 2
MEAN_RELATIVE = 0.02


def check(T: np.ndarray, exact: np.ndarray, judged: np.ndarray | None = None) -> None:
    """Reachability outside the band and the mean relative error where both are finite, on
    the ``judged`` cells (all by default)."""
    reach = np.isfinite(exact)
    band = ndimage.binary_dilation(reach, iterations=BAND_CELLS) & ~ndimage.binary_erosion(
        reach, iterations=BAND_CELLS
    )
    if judged is not None:
        band |= ~judged
    wrong = ~band & (np.isfinite(T) != reach)
    assert not wrong.any(), f"{wrong.sum()} cells misclassified outside the {BAND_CELLS}-cell band"
    both = np.isfinite(T) & reach & (exact > 0) & ~band
    relative = np.abs(T[both] - exact[both]) / exact[both]
    assert relative.mean() <= MEAN_RELATIVE, f"mean relative error {relative.mean():.2%}"


@pytest.mark.parametrize("name", ["still", "weak", "strong"])
def test_disk_cases_of_the_benchmark(name):
    case = disk_case(name, 201)
    check(min_time_to_reach(case.target_sdf, case.u, case.v, case.speed, case.dx), case.exact)


@pytest.mark.parametrize("magnitude", [0.4, 0.8, 1.3, 2.0])
@pytest.mark.parametrize("angle_deg", [30.0, 135.0, 250.0])
def test_uniform_oblique_currents_weaker_and_stronger_than_the_vehicle(magnitude, angle_deg):
    angle = np.radians(angle_deg)
    case = DiskCase(161, (magnitude * np.cos(angle), magnitude * np.sin(angle)))
    check(min_time_to_reach(case.target_sdf, case.u, case.v, case.speed, case.dx), case.exact)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_solid_body_vortex_up_to_twice_the_speed(direction):
    """Rotation about the target's centre is tangential, so it never changes the distance to
    it: V = (r − r0)/s exactly, however fast the water turns (|w| = 2s at 400 m). That holds
    on the grid's inscribed disk, whose circles the water follows without leaving the grid;
    in the corners the water crosses the grid's edge faster than the vehicle, and a path that
    leaves the grid has left the problem."""
    n, size, r0, speed = 161, 800.0, 40.0, 0.5
    coords = np.linspace(0.0, size, n)
    x, y = np.meshgrid(coords, coords)
    cx = cy = size / 2
    omega = direction * 2.0 * speed / 400.0
    u, v = -omega * (y - cy), omega * (x - cx)
    r = np.hypot(x - cx, y - cy)
    exact = np.maximum(r - r0, 0.0) / speed
    T = min_time_to_reach(r - r0, u, v, speed, coords[1] - coords[0])
    check(T, exact, judged=r < size / 2)
    fast_water = (np.hypot(u, v) > 1.5 * speed) & (r < size / 2)
    assert fast_water.sum() > 1000  # the case does exercise currents stronger than the vehicle


def test_a_wall_the_path_must_go_around():
    """Still water, a disk below a 20 m wall (y ∈ [490, 510]) with a gap at x ∈ [650, 750]:
    from the upper left the shortest path bends round the gap's left edge, to the corner
    (650, 510), down its 20 m side, then straight to the disk; below the wall it is straight."""
    n = 161
    h = 1000.0 / (n - 1)
    x, y = np.meshgrid(np.linspace(0, 1000, n), np.linspace(0, 1000, n))
    centre, radius = np.array([500.0, 250.0]), 50.0
    target = np.hypot(x - centre[0], y - centre[1]) - radius
    wall = np.minimum(
        rectangle_sdf(x, y, -100, 650, 490, 510), rectangle_sdf(x, y, 750, 1100, 490, 510)
    )
    still = np.zeros((n, n))
    T = min_time_to_reach(target, still, still, 1.0, h, obstacle=wall)
    upper_left = (x < 550) & (y > 600)
    detour = np.hypot(x - 650, y - 510) + 20.0 + np.hypot(650 - centre[0], 490 - centre[1]) - radius
    below = (y < 470) & (target > 0)
    assert np.isinf(T[wall <= 0]).all() and np.isfinite(T[wall > 0]).all()
    for region, exact in ((upper_left, detour), (below, target)):
        relative = np.abs(T[region] - exact[region]) / exact[region]
        assert relative.mean() <= MEAN_RELATIVE, f"mean relative error {relative.mean():.2%}"
