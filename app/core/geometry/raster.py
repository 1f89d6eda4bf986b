"""Polygons onto the grid: cell masks and exact signed distances (the distance kernel).

The solvers place a set's boundary inside a cell from its signed distance, so the distance to
the polygon boundary is computed exactly per cell centre, by a compiled loop over candidate
segments gathered per tile.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numba import njit

from app.core.grid import Grid

__all__ = ["rasterize", "signed_distance"]

_TILE = 16  # cells per side of the tiles the distance transform gathers candidate segments for


def rasterize(geom: shapely.Geometry, grid: Grid) -> np.ndarray:
    """Cells whose centre lies in the closed area ``geom`` (metres, in ``grid``'s CRS).

    Returns
    -------
    ndarray of bool, shape (ny, nx)
        True inside or on the boundary, so that ``mask == (signed_distance(geom) <= 0)``.

    ``geom`` is prepared in place (shapely caches a spatial index on it; its shape is unchanged).
    """
    if geom.is_empty:
        return np.zeros(grid.shape, dtype=bool)
    shapely.prepare(geom)
    X, Y = grid.meshgrid()
    return shapely.intersects_xy(geom, X, Y)


def signed_distance(geom: shapely.Geometry, grid: Grid) -> np.ndarray:
    """Exact signed distance from each cell centre to the boundary of the area ``geom``.

    Negative inside, positive outside, zero on the boundary; ``+inf`` everywhere for an empty
    geometry (no set to reach). The boundary keeps its true sub-cell position, which the MTTR
    solvers use instead of the half-cell staircase of a rasterized mask.

    Parameters
    ----------
    geom : Polygon or MultiPolygon
        Area in metres of ``grid``'s CRS.
    grid : Grid

    Returns
    -------
    ndarray of float64, shape (ny, nx)
        Metres.
    """
    if geom.is_empty:
        return np.full(grid.shape, np.inf)
    distance = _boundary_distance(geom, grid)
    return np.where(rasterize(geom, grid), -distance, distance)


def _boundary_distance(geom: shapely.Geometry, grid: Grid) -> np.ndarray:
    """Unsigned distance (m) from every cell centre to the nearest boundary segment, exactly.

    Per-point nearest-neighbour queries cost microseconds each, too slow for 10⁵–10⁶ cells, so
    candidates are gathered per tile of ``_TILE``² cells instead: if the tile centre ``c`` is at
    distance ``d_c`` from the boundary and every cell of the tile within ``r`` of ``c``, each
    cell's nearest segment lies within ``d_c + 2r`` of ``c``. Distances to those candidates are
    then computed by a compiled loop, in coordinates relative to the grid origin.
    """
    a, b = _segments(geom, grid.x0, grid.y0)
    tree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))
    ab = b - a
    ab2 = np.einsum("ij,ij->i", ab, ab)
    xs = grid.dx * np.arange(grid.nx)
    ys = grid.dy * np.arange(grid.ny)
    i0 = np.arange(0, grid.nx, _TILE)
    j0 = np.arange(0, grid.ny, _TILE)
    i1 = np.minimum(i0 + _TILE, grid.nx)
    j1 = np.minimum(j0 + _TILE, grid.ny)
    tile_j, tile_i = (
        g.ravel() for g in np.meshgrid(np.arange(len(j0)), np.arange(len(i0)), indexing="ij")
    )
    cx = 0.5 * (xs[i0] + xs[i1 - 1])[tile_i]
    cy = 0.5 * (ys[j0] + ys[j1 - 1])[tile_j]
    half_diagonal = 0.5 * np.hypot((xs[i1 - 1] - xs[i0])[tile_i], (ys[j1 - 1] - ys[j0])[tile_j])
    centres = shapely.points(cx, cy)
    (which, _), nearest = tree.query_nearest(centres, return_distance=True, all_matches=False)
    reach = np.empty(len(centres))
    reach[which] = nearest
    reach = (reach + 2.0 * half_diagonal) * (1.0 + 1e-9) + 1e-9
    tile_of, seg = tree.query(centres, predicate="dwithin", distance=reach)
    order = np.argsort(tile_of, kind="stable")
    tile_of, seg = tile_of[order], seg[order]
    starts = np.searchsorted(tile_of, np.arange(len(centres) + 1))
    out = np.empty(grid.shape)
    _tile_distances(
        xs, ys, i0[tile_i], i1[tile_i], j0[tile_j], j1[tile_j], cx, cy, starts, seg, a, ab, ab2, out
    )
    return out


@njit(cache=True)
def _tile_distances(xs, ys, col0, col1, row0, row1, cx, cy, starts, seg, a, ab, ab2, out):
    """``out[row, col]`` = distance from ``(xs[col], ys[row])`` to the nearest candidate segment.

    Tile ``t`` spans rows ``row0[t]:row1[t]`` and columns ``col0[t]:col1[t]`` around its centre
    ``c = (cx[t], cy[t])``; its candidates
    are ``seg[starts[t]:starts[t + 1]]``, segment ``s`` running from ``a[s]`` to ``a[s] + ab[s]``
    (``ab2[s] = |ab[s]|²``). Candidates are visited in order of their distance ``e`` to the
    tile centre ``c``; ``e - |p - c|`` bounds the distance from cell ``p`` from below, so the
    scan of a cell stops as soon as that bound exceeds the best distance found.
    """
    for t in range(len(starts) - 1):
        cand = seg[starts[t] : starts[t + 1]]
        to_centre = np.empty(len(cand))
        for k in range(len(cand)):
            to_centre[k] = _point_segment_d2(cx[t], cy[t], a, ab, ab2, cand[k])
        order = np.argsort(to_centre)
        cand = cand[order]
        to_centre = np.sqrt(to_centre[order])
        for row in range(row0[t], row1[t]):
            py = ys[row]
            for col in range(col0[t], col1[t]):
                px = xs[col]
                offset = math.hypot(px - cx[t], py - cy[t])
                best = np.inf
                for k in range(len(cand)):
                    bound = to_centre[k] - offset
                    if bound > 0.0 and bound * bound >= best:
                        break
                    best = min(best, _point_segment_d2(px, py, a, ab, ab2, cand[k]))
                out[row, col] = math.sqrt(best)


@njit(cache=True, inline="always")
def _point_segment_d2(px, py, a, ab, ab2, s):
    """Squared distance from ``(px, py)`` to segment ``s``."""
    apx = px - a[s, 0]
    apy = py - a[s, 1]
    along = min(max((apx * ab[s, 0] + apy * ab[s, 1]) / ab2[s], 0.0), 1.0)
    ex = apx - along * ab[s, 0]
    ey = apy - along * ab[s, 1]
    return ex * ex + ey * ey


def _segments(geom: shapely.Geometry, x0: float, y0: float) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points, (M, 2) each, of every non-degenerate boundary segment, shifted."""
    rings = shapely.get_parts(shapely.boundary(geom))
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    coords = coords - (x0, y0)
    a, b = coords[:-1], coords[1:]
    keep = (ring_of[:-1] == ring_of[1:]) & np.any(a != b, axis=1)
    return a[keep], b[keep]
