"""The heading field points down the gradient of V (paper eq. 8)."""

import numpy as np
import pytest

from app.core.reach import optimal_heading
from app.core.reach.analytic import disk_case


def analytic_heading(case):
    """For a uniform current the optimal heading is constant along the optimal track and aims
    from the drifted position x + wT at the disk centre."""
    with np.errstate(invalid="ignore"):
        ax = case.centre[0] - case.x - case.current[0] * case.exact
        ay = case.centre[1] - case.y - case.current[1] * case.exact
        n = np.hypot(ax, ay)
        return ax / n, ay / n


@pytest.mark.parametrize("name", ["still", "weak", "strong"])
def test_heading_of_exact_field_matches_analytic_heading(name):
    case = disk_case(name, 201)
    hx, hy = optimal_heading(case.exact, case.dx)
    ex, ey = analytic_heading(case)
    reachable = np.isfinite(case.exact)
    # Away from the target (V has a kink on its boundary) and from the edge of the reachable set.
    interior = reachable & (case.exact > 10)
    for _ in range(2):
        interior[1:-1, 1:-1] &= (
            reachable[:-2, 1:-1] & reachable[2:, 1:-1] & reachable[1:-1, :-2] & reachable[1:-1, 2:]
        )
    interior[[0, -1], :] = interior[:, [0, -1]] = False
    angle = np.degrees(np.arccos(np.clip(hx * ex + hy * ey, -1, 1)))[interior]
    assert interior.sum() > 1000
    assert np.all(np.isfinite(angle))
    assert np.percentile(angle, 99) < 1.0
    assert angle.max() < 5.0


def test_heading_is_unit_where_defined_and_nan_where_unreachable():
    case = disk_case("strong", 101)
    hx, hy = optimal_heading(case.exact, case.dx)
    finite = np.isfinite(case.exact) & (case.exact > 0)
    np.testing.assert_allclose(np.hypot(hx, hy)[finite], 1.0, atol=1e-12)
    assert np.isnan(hx[~np.isfinite(case.exact)]).all()
    assert np.isnan(hy[case.exact == 0]).all()


def test_one_sided_difference_next_to_unreachable_cells():
    V = np.array([[np.inf, 2.0, 1.0, 0.0, 1.0]] * 3)
    hx, hy = optimal_heading(V, 1.0)
    assert hx[1, 1] == pytest.approx(1.0)  # only the east neighbour is finite
    assert hy[1, 1] == pytest.approx(0.0)
    assert hx[1, 4] == pytest.approx(-1.0)  # grid edge: one-sided towards the west
