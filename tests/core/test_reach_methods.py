"""Both MTTR methods against each other and against exact cases that mix them.

The per-method files test each solver's own accuracy on the disk cases; here the two are held
to the same exact answers in flows that matter for the policies (a current much stronger
than the vehicle running along a bank) and to each other in a flow with no closed form.
"""

import numpy as np
import pytest

from app.core.reach import min_time_to_reach


def bank_case(n=121, current=0.67, speed=0.1, length=600.0):
    """Bank = the half-plane x ≤ 0 (signed distance x); current along it, much stronger than
    the push. Exact: the push goes straight at the bank, T = x / speed; the current only
    carries the drifter along the bank."""
    dx = length / (n - 1)
    coords = np.linspace(-50.0, length - 50.0, n)
    X, _Y = np.meshgrid(coords, coords)
    u = np.zeros_like(X)
    v = np.full_like(X, -current)
    return X, dx, u, v, speed, np.maximum(X, 0.0) / speed


@pytest.mark.parametrize("method", ["fast", "levelset"])
@pytest.mark.parametrize("current", [0.0, 0.67, 3.0])
def test_push_onto_a_bank_along_a_strong_current(method, current):
    # Only cells whose straight push stays inside the domain over its whole duration count:
    # the current carries the drifter downstream by current·T.
    X, dx, u, v, speed, exact = bank_case(current=current)
    T = min_time_to_reach(X, u, v, speed, dx, method=method)
    Y = np.meshgrid(X[0], X[0])[1]
    drift = current * exact
    inside = (Y - drift) > X[0, 0] + 2 * dx
    assert np.isfinite(T[inside]).all(), (
        "cells that can be pushed onto the bank were marked unreachable"
    )
    err = np.abs(T - exact)[inside]
    scale = exact[inside].mean()
    # Stated tolerance: mean error ≤ 1 % of the mean time, max error ≤ 2 cells of push time.
    assert err.mean() <= 0.01 * scale
    assert err.max() <= 2 * dx / speed


def swirl_flow(n=161, size=800.0):
    """A smooth, divergence-free flow with a vortex and a shear: stronger than the vehicle in
    places, with no closed-form MTTR."""
    dx = size / (n - 1)
    c = np.linspace(0.0, size, n)
    X, Y = np.meshgrid(c, c)
    psi = 60.0 * np.sin(np.pi * X / size) * np.sin(np.pi * Y / size) + 0.3 * Y
    gy, gx = np.gradient(psi, dx, dx)
    return X, Y, dx, gy, -gx


def test_methods_agree_on_a_non_uniform_flow():
    X, Y, dx, u, v = swirl_flow()
    sdf = np.hypot(X - 500, Y - 300) - 40
    fast = min_time_to_reach(sdf, u, v, 0.4, dx, method="fast")
    level = min_time_to_reach(sdf, u, v, 0.4, dx, method="levelset")
    assert np.abs(u).max() > 0.4  # the flow beats the vehicle somewhere
    both = np.isfinite(fast) & np.isfinite(level)
    # Reachability agrees except within 2 cells of the reachable set's edge.
    disagree = np.isfinite(fast) != np.isfinite(level)
    edge = np.zeros_like(disagree)
    finite = np.isfinite(level)
    for shift in range(-2, 3):
        for axis in (0, 1):
            edge |= np.roll(finite, shift, axis) != finite
    assert not (disagree & ~edge).any()
    # Away from that edge band and the target itself (V < 10 s), times agree within 2 % on
    # average. The fast solver is first order: where |w| ≈ s (south half here) its error
    # converges slowly (+11 % at this 161² grid, +6 % at 321², measured), hence 15 % at the
    # 99th percentile.
    away = both & ~edge & (level > 10)
    rel = np.abs(fast - level)[away] / level[away]
    assert rel.mean() < 0.02
    assert np.percentile(rel, 99) < 0.15
