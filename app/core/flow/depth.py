"""Water depth per cell for the synthetic current: the bend-aware channel model
:class:`ChannelDepth` and depths interpolated from measured points
(:mod:`app.core.flow.synthetic`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from app.core.checks import parse_spacing
from app.core.errors import InvalidFlow
from app.core.flow.streamflow import EIGHT, StreamFlow, flow_number, water_mask

__all__ = ["DEPTH_POINT_NEIGHBOURS", "ChannelDepth", "channel_depth", "depth_from_points"]


DEPTH_POINT_NEIGHBOURS = 8
"""Measured depth points each cell's depth is interpolated from (inverse distance squared)."""


@dataclass(frozen=True)
class ChannelDepth:
    """Depth model of a river channel: a parabolic cross-section between the banks whose
    deepest point (the thalweg) moves toward the outer bank of bends.

    For each water cell, with ``d₁`` its distance to the nearest bank, ``d₂`` to the nearest
    land of another piece (the bank across the channel, or the island or tongue between two
    branches), both less half a cell (bank faces lie half a cell from land-cell centres):

    - local width ``W = d₁ + d₂`` and position across it ``p ∈ [0, 1]`` from the inner bank of
      the bend (``p = d₁ / W`` when the nearest bank is the inner one, ``1 − d₁ / W`` when it
      is the outer one);
    - the bend's curvature ``κ`` (1/m): that of the streamlines of the uniform-depth potential
      flow on the same mask, smoothed over half the median channel width; the inner bank is
      the one on the side toward which the streamlines turn;
    - thalweg position ``p₀ = (1 + s) / 2`` with the shift ``s = min(SHIFT_MAX,
      bend_shift · W · |κ|)`` (``W · |κ|`` is width over radius of curvature; ``s = 0`` in a
      straight reach, where the section is symmetric);
    - depth ``h = bank_depth + (max_depth − bank_depth) · (1 − ((p − p₀) / L)²)`` with
      ``L = p₀`` on the inner side (``p < p₀``) and ``1 − p₀`` on the outer: two half
      parabolas, ``bank_depth`` at both banks and ``max_depth`` at the thalweg.

    Open ends of the grid are not banks (the channel is continued straight past them). The
    discharge through each branch is still set by the bank fractions; the depth decides only
    how it spreads across the section. Parameters (m, m, dimensionless): ``0 < bank_depth ≤
    max_depth``, ``bend_shift ≥ 0`` (0: symmetric sections everywhere).
    """

    max_depth: float
    bank_depth: float
    bend_shift: float = 1.0

    SHIFT_MAX = 0.8
    """Largest thalweg shift, as a fraction of the half-width: the thalweg stays at least a
    tenth of the width from the outer bank."""

    def checked(self) -> ChannelDepth:
        """This model with its numbers validated (InvalidFlow naming the field)."""
        max_depth = flow_number(self.max_depth, "max_depth", "m")
        bank_depth = flow_number(self.bank_depth, "bank_depth", "m")
        bend_shift = flow_number(self.bend_shift, "bend_shift", "(dimensionless)")
        if max_depth <= 0:
            raise InvalidFlow(f"max_depth must be > 0 m, got {max_depth}")
        if not 0 < bank_depth <= max_depth:
            raise InvalidFlow(
                f"bank_depth must be > 0 m and at most the thalweg depth max_depth "
                f"({max_depth:g} m), got {bank_depth}"
            )
        if bend_shift < 0:
            raise InvalidFlow(f"bend_shift must be ≥ 0, got {bend_shift}")
        return ChannelDepth(max_depth, bank_depth, bend_shift)


def channel_depth(
    water: np.ndarray,
    spacing: float | tuple[float, float],
    potential: StreamFlow,
    model: ChannelDepth,
) -> np.ndarray:
    """Depth per cell (m, NaN on land) of :class:`ChannelDepth` on a water mask.

    ``potential`` is a uniform-depth flow on ``water`` (any non-zero discharge, either sign):
    its streamlines give the bends' curvature and which bank is the outer one.
    """
    water = water_mask(water)
    model = model.checked()
    dx, dy = parse_spacing(spacing)
    cell = min(dx, dy)
    d1, d2, toward = _bank_distances(water, dx, dy)
    d1 = np.maximum(d1 - 0.5 * cell, 0.0)
    d2 = np.maximum(d2 - 0.5 * cell, 0.0)
    width = d1 + d2
    near = np.divide(d1, width, out=np.full(water.shape, 0.5), where=width > 0)

    # Unit tangent of the potential flow, lightly smoothed (the staircase banks), and the
    # signed curvature of its streamlines (> 0 turning left): κ = (t·∇t)·n, n = (−t_y, t_x).
    tx = _smooth(potential.u, water, 1.0, 1.0)
    ty = _smooth(potential.v, water, 1.0, 1.0)
    speed = np.hypot(tx, ty)
    valid = water & (speed > 0)
    tx = np.divide(tx, speed, out=np.zeros_like(tx), where=speed > 0)
    ty = np.divide(ty, speed, out=np.zeros_like(ty), where=speed > 0)
    dtx_dy, dtx_dx = np.gradient(tx, dy, dx)
    dty_dy, dty_dx = np.gradient(ty, dy, dx)
    kappa = tx * (tx * dty_dx + ty * dty_dy) - ty * (tx * dtx_dx + ty * dtx_dy)
    sigma = 0.25 * float(np.median(width[water])) if valid.any() else 0.0
    sigma = max(sigma, cell)
    kappa = _smooth(np.where(valid, kappa, 0.0), valid, sigma / dy, sigma / dx)

    # The nearest bank is the inner one when it lies on the side the streamlines turn to.
    inner = (toward[0] * -ty + toward[1] * tx) * kappa > 0
    p = np.where(inner, near, 1.0 - near)
    shift = np.minimum(ChannelDepth.SHIFT_MAX, model.bend_shift * width * np.abs(kappa))
    p0 = 0.5 * (1.0 + shift)
    half = np.where(p < p0, p0, 1.0 - p0)
    profile = 1.0 - ((p - p0) / half) ** 2
    depth = model.bank_depth + (model.max_depth - model.bank_depth) * np.clip(profile, 0, 1)
    return np.where(water, depth, np.nan)


def depth_from_points(
    water: np.ndarray,
    spacing: float | tuple[float, float],
    rows: np.ndarray,
    cols: np.ndarray,
    depths: np.ndarray,
    *,
    neighbours: int = DEPTH_POINT_NEIGHBOURS,
) -> np.ndarray:
    """Depth per cell (m, NaN on land) interpolated from measured points.

    Points are at fractional cell indices ``(rows, cols)`` (cell centre ``[j, i]`` is ``(j,
    i)``), each with a depth > 0 m; a cell takes the inverse-distance-squared mean of its
    ``neighbours`` nearest points (distances in metres), so the field is the measured depth
    at a point's own position and stays between the smallest and largest point depth. The
    distance is straight, over land too: points on one side of an island inform the other.
    """
    water = water_mask(water)
    dx, dy = parse_spacing(spacing)
    ny, nx = water.shape
    rows = np.asarray(rows, dtype=float).ravel()
    cols = np.asarray(cols, dtype=float).ravel()
    depths = np.asarray(depths, dtype=float).ravel()
    if not rows.size or rows.shape != cols.shape or rows.shape != depths.shape:
        raise InvalidFlow(
            f"depth points need as many rows, cols and depths, at least one; got {rows.size}, "
            f"{cols.size} and {depths.size}"
        )
    for k in range(rows.size):
        if not (math.isfinite(depths[k]) and depths[k] > 0):
            raise InvalidFlow(
                f"depth point {k}: depth must be a finite number > 0 m, got {depths[k]}"
            )
        if not (-0.5 <= rows[k] <= ny - 0.5 and -0.5 <= cols[k] <= nx - 0.5):
            raise InvalidFlow(
                f"depth point {k} at (row {rows[k]:.1f}, col {cols[k]:.1f}) is off the "
                f"{ny} × {nx} grid of the modelled reach"
            )
    tree = cKDTree(np.column_stack([rows * dy, cols * dx]))
    j, i = np.nonzero(water)
    k = min(int(neighbours), rows.size)
    dist, index = tree.query(np.column_stack([j * dy, i * dx]), k=k)
    dist, index = dist.reshape(j.size, k), index.reshape(j.size, k)
    weight = 1.0 / np.maximum(dist, 1e-9 * min(dx, dy)) ** 2
    out = np.full(water.shape, np.nan)
    out[j, i] = np.sum(weight * depths[index], axis=1) / np.sum(weight, axis=1)
    return out


def _bank_distances(
    water: np.ndarray, dx: float, dy: float
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Per cell: distance (m) to the nearest land cell's centre, to the nearest land cell of
    another land piece, and the vector (x, y in metres) toward the first.

    The mask is continued straight past the grid's edges (edge values repeated) far enough
    that the open ends do not count as banks.
    """
    sampling = (dy, dx)
    first = ndimage.distance_transform_edt(np.pad(water, 1, mode="edge"), sampling=sampling)
    pad = int(np.ceil(first.max() / min(dx, dy))) + 2
    wide = np.pad(water, pad, mode="edge")
    inside = (slice(pad, pad + water.shape[0]), slice(pad, pad + water.shape[1]))
    labels, _ = ndimage.label(~wide, structure=EIGHT)
    d1, (rows, cols) = ndimage.distance_transform_edt(wide, sampling=sampling, return_indices=True)
    nearest = labels[rows, cols]
    d2 = d1.copy()
    for k in np.unique(nearest[inside][water]):
        others = ~wide & (labels != k)
        if others.any():
            here = nearest == k
            d2[here] = ndimage.distance_transform_edt(~others, sampling=sampling)[here]
    j, i = np.mgrid[0 : wide.shape[0], 0 : wide.shape[1]]
    toward = ((cols - i)[inside] * dx, (rows - j)[inside] * dy)
    return d1[inside], d2[inside], toward


def _smooth(f: np.ndarray, weight: np.ndarray, sigma_rows: float, sigma_cols: float) -> np.ndarray:
    """Gaussian average of ``f`` over the cells where ``weight`` is true (normalized)."""
    w = weight.astype(float)
    num = ndimage.gaussian_filter(np.where(weight, f, 0.0), (sigma_rows, sigma_cols))
    den = ndimage.gaussian_filter(w, (sigma_rows, sigma_cols))
    return np.divide(num, den, out=np.zeros_like(num), where=den > 1e-9)
