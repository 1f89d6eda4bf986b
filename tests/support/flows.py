"""A synthetic forked channel for the flow tests (tests/core/test_flow_synthetic.py,
tests/core/test_flow_conveyance.py)."""

import numpy as np


def fork(ny=90, nx=150):
    """A wavy channel flowing east that splits around a widening tongue from column 80 on."""
    j, i = np.mgrid[0:ny, 0:nx]
    south = 20 + 6 * np.sin(2 * np.pi * i / nx)
    north = 70 + 4 * np.cos(2 * np.pi * i / 75)
    water = (j > south) & (j < north)
    tongue = (i >= 80) & (np.abs(j - 45 - 0.1 * (i - 80)) < 2 + 0.08 * (i - 80))
    water &= ~tongue
    banks = {(0, 0): 0.0, (ny - 1, 0): 1.0, (46, nx - 1): 0.8}
    return water, banks


def branch_rows(water, col):
    """Row slices of the southern and northern branch in a column that crosses the tongue."""
    land = np.flatnonzero(~water[:, col])
    tongue = land[(land > 30) & (land < 65)]
    return slice(0, tongue.min()), slice(tongue.max() + 1, None)
