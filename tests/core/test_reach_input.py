"""Input checking of min_time_to_reach: every bad argument is a clear ValueError subclass."""

import numpy as np
import pytest

from app.core import errors
from app.core.reach import mask_to_signed_distance, min_time_to_reach


def still(n=21):
    target = np.zeros((n, n), dtype=bool)
    target[n // 2, n // 2] = True
    return target, np.zeros((n, n)), np.zeros((n, n))


@pytest.mark.parametrize(
    ("change", "error", "words"),
    [
        (dict(u=np.zeros((21, 20))), errors.InvalidFlow, "shape"),
        (dict(u=np.zeros(21)), errors.InvalidArray, "2-D"),
        (dict(u=np.zeros((2, 2)), v=np.zeros((2, 2))), errors.InvalidArray, "3 × 3"),
        (dict(u=np.full((21, 21), "a")), errors.InvalidArray, "dtype"),
        (dict(u=np.where(np.eye(21, dtype=bool), np.nan, 0.0)), errors.InvalidFlow, "NaN"),
        (dict(v=np.full((21, 21), np.inf)), errors.InvalidFlow, "non-finite"),
        (dict(speed=0.0), errors.InvalidSpeed, "> 0"),
        (dict(speed=-1.0), errors.InvalidSpeed, "> 0"),
        (dict(speed=np.nan), errors.InvalidSpeed, "finite"),
        (dict(speed="fast"), errors.InvalidSpeed, "number"),
        (dict(spacing=0.0), errors.InvalidSpacing, "> 0"),
        (dict(spacing=(1.0, -2.0)), errors.InvalidSpacing, "dy"),
        (dict(spacing=(1.0, 2.0, 3.0)), errors.InvalidSpacing, "pair"),
        (dict(target=np.zeros((21, 21), dtype=bool)), errors.EmptyTarget, "no cell"),
        (dict(target=np.zeros((20, 21), dtype=bool)), errors.InvalidArray, "target has shape"),
        (dict(target=np.zeros((21, 21), dtype=np.int8)), errors.InvalidArray, "boolean mask"),
        (dict(target=np.full((21, 21), np.nan)), errors.InvalidArray, "NaN"),
        (dict(horizon=-5), errors.InvalidInput, "horizon"),
        (dict(method="magic"), errors.InvalidInput, "method"),
        (dict(method="fast", scheme="weno5"), errors.InvalidInput, "scheme"),
        (dict(scheme="weno3"), errors.InvalidInput, "scheme"),
    ],
)
def test_bad_argument_is_named(change, error, words):
    target, u, v = still()
    args = dict(target=target, u=u, v=v, speed=1.0, spacing=1.0) | change
    with pytest.raises(error, match=words) as info:
        min_time_to_reach(**args)
    assert isinstance(info.value, ValueError)


def test_target_inside_obstacle_is_rejected():
    target, u, v = still()
    obstacle = np.zeros_like(target)
    obstacle[8:13, 8:13] = True
    with pytest.raises(errors.TargetInObstacle, match="1 target cell"):
        min_time_to_reach(target, u, v, 1.0, 1.0, obstacle=obstacle)


def test_mask_signed_distance_puts_boundary_half_a_cell_out():
    mask = np.zeros((11, 11), dtype=bool)
    mask[5, 5:] = True
    sdf = mask_to_signed_distance(mask, 2.0, 2.0)
    assert sdf[5, 5] == pytest.approx(-1.0)
    assert sdf[5, 4] == pytest.approx(1.0)
    assert sdf[5, 0] == pytest.approx(9.0)
    assert sdf[0, 5] == pytest.approx(9.0)
