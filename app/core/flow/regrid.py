"""Regrid a current given at points or on a foreign raster onto the water cells of a Grid.

Model output comes in its own coordinates (lon/lat, or another projection) with components
along its own axes (east/north, or that projection's x/y). Both are carried to the mission
grid: positions are transformed with PROJ, and each vector is rotated by the local angle
between the two frames (UTM grid north differs from true north by the meridian convergence,
up to a few degrees). Every water cell must receive a finite value: a cell outside the data, a
missing value or an implausible speed is an error, never a silent zero. Land cells get 0.
"""

from __future__ import annotations

import functools

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError
from scipy.interpolate import LinearNDInterpolator, RegularGridInterpolator
from scipy.spatial import Delaunay, QhullError
from threadpoolctl import threadpool_limits

from app.core.checks import positive_finite
from app.core.errors import FlowNotCovered, InvalidArray, InvalidFlow, InvalidInput
from app.core.grid import Grid

__all__ = ["MAX_SPEED", "as_crs", "regrid_points", "regrid_raster"]

MAX_SPEED = 15.0
"""Fastest plausible current, m/s; larger values are taken for undeclared fill values."""

_LONLAT = CRS.from_epsg(4326)


def as_crs(crs: CRS | int | str) -> CRS:
    """A pyproj CRS from a CRS, an EPSG code or any string PROJ understands.

    Raises :class:`InvalidInput` naming the value PROJ rejects.
    """
    if isinstance(crs, CRS):
        return crs
    try:
        return CRS.from_user_input(crs)
    except CRSError:
        raise InvalidInput(f"{crs!r} is not a coordinate reference system PROJ knows") from None


def regrid_points(
    grid: Grid,
    water: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    *,
    crs: CRS | int | str,
    frame: CRS | int | str | None = None,
    max_speed: float = MAX_SPEED,
) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of scattered current samples on their Delaunay triangulation.

    Parameters
    ----------
    grid : Grid
        Mission grid.
    water : ndarray of bool, shape (ny, nx)
        Cells that need a current.
    x, y : ndarray of float, shape (n,)
        Sample positions in ``crs`` (lon, lat in degrees for a geographic CRS).
    u, v : ndarray of float, shape (n,)
        Components along the axes of ``frame`` (east, north for a geographic one), m/s.
    crs : pyproj.CRS, EPSG code or str
        CRS of the positions.
    frame : pyproj.CRS, EPSG code or str, optional
        CRS whose axes the components follow; ``crs`` by default.
    max_speed : float
        Largest speed accepted in a water cell, m/s.

    Returns
    -------
    u, v : ndarray of float64, shape (ny, nx)
        Current along the grid's x and y axes, m/s; 0 on land.

    Raises
    ------
    FlowNotCovered
        Water cells lie outside the convex hull of the samples, or get NaN from them.
    InvalidFlow
        Fewer than 3 distinct, non-collinear samples; a speed above ``max_speed``.
    """
    water = _water(grid, water)
    max_speed = positive_finite(max_speed, "max_speed", InvalidInput, "m/s")
    crs = as_crs(crs)
    frame = crs if frame is None else as_crs(frame)
    x, y, u, v = (np.asarray(a, dtype=np.float64).ravel() for a in (x, y, u, v))
    if not x.size == y.size == u.size == v.size:
        raise InvalidArray(f"x, y, u, v have {x.size}, {y.size}, {u.size}, {v.size} values")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise InvalidFlow("sample positions must be finite numbers")
    gx, gy = _transform(crs, grid, x, y)
    u, v = _to_grid_axes(u, v, gx, gy, frame, grid)
    # Coordinates relative to the grid origin keep the triangle geometry well conditioned.
    X, Y = grid.meshgrid()
    targets = np.column_stack([X[water] - grid.x0, Y[water] - grid.y0])
    # scipy computes each triangle's barycentric transform with its own tiny LAPACK call;
    # threaded OpenBLAS turns each into a thread hand-off, 10-100x slower on a busy machine.
    with threadpool_limits(1, user_api="blas"):
        try:
            triangulation = Delaunay(np.column_stack([gx - grid.x0, gy - grid.y0]))
        except (QhullError, ValueError):
            raise InvalidFlow(
                f"the {x.size} sample point(s) do not span an area (fewer than 3, or all on a line)"
            ) from None
        outside = triangulation.find_simplex(targets) < 0
        _report_outside(grid, water, outside, "the convex hull of the data points")
        values = LinearNDInterpolator(triangulation, np.column_stack([u, v]))(targets)
    return _checked(grid, water, values[:, 0], values[:, 1], max_speed)


def regrid_raster(
    grid: Grid,
    water: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    *,
    crs: CRS | int | str,
    frame: CRS | int | str | None = None,
    max_speed: float = MAX_SPEED,
) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear interpolation of a current on a regular raster of another CRS.

    Parameters
    ----------
    grid, water, crs, frame, max_speed
        As in :func:`regrid_points`.
    xs : ndarray of float, shape (mx,)
        Raster column coordinates in ``crs``, strictly monotonic (longitudes may be 0–360).
    ys : ndarray of float, shape (my,)
        Raster row coordinates in ``crs``, strictly monotonic.
    u, v : ndarray of float, shape (my, mx)
        Components along the axes of ``frame``, m/s; NaN where the model has no value.

    Returns
    -------
    u, v : ndarray of float64, shape (ny, nx)
        Current along the grid's x and y axes, m/s; 0 on land.

    Raises
    ------
    FlowNotCovered
        Water cells lie outside the raster or next to its missing values.
    InvalidFlow
        Axes not monotonic or not matching the arrays; a speed above ``max_speed``.
    """
    water = _water(grid, water)
    max_speed = positive_finite(max_speed, "max_speed", InvalidInput, "m/s")
    crs = as_crs(crs)
    frame = crs if frame is None else as_crs(frame)
    xs, ys = (np.asarray(a, dtype=np.float64) for a in (xs, ys))
    u, v = (np.asarray(a, dtype=np.float64) for a in (u, v))
    if xs.ndim != 1 or ys.ndim != 1 or u.shape != (ys.size, xs.size) or v.shape != u.shape:
        raise InvalidArray(
            f"raster axes of {xs.size} columns and {ys.size} rows do not match u {u.shape} "
            f"and v {v.shape}"
        )
    xs, u, v = _ascending(xs, u, v, 1, "column")
    ys, u, v = _ascending(ys, u, v, 0, "row")
    X, Y = grid.meshgrid()
    gx, gy = X[water], Y[water]
    tx, ty = _transform(grid, crs, gx, gy)
    if crs.is_geographic and xs[-1] > 180.0:
        tx = np.mod(tx, 360.0)
    outside = (tx < xs[0]) | (tx > xs[-1]) | (ty < ys[0]) | (ty > ys[-1])
    _report_outside(grid, water, outside, "the extent of the raster")
    points = np.column_stack([ty, tx])
    cu = RegularGridInterpolator((ys, xs), u, bounds_error=False)(points)
    cv = RegularGridInterpolator((ys, xs), v, bounds_error=False)(points)
    cu, cv = _to_grid_axes(cu, cv, gx, gy, frame, grid)
    return _checked(grid, water, cu, cv, max_speed)


def _water(grid: Grid, water: np.ndarray) -> np.ndarray:
    water = np.asarray(water)
    if water.dtype != bool or water.shape != grid.shape:
        raise InvalidArray(
            f"water must be a boolean mask of the grid's shape {grid.shape}, "
            f"got {water.dtype} {water.shape}"
        )
    if not water.any():
        raise InvalidArray("water mask has no water cell: there is no current to import")
    return water


def _crs_of(side: CRS | Grid) -> CRS:
    return CRS.from_epsg(side.epsg) if isinstance(side, Grid) else side


def _transform(
    source: CRS | Grid, target: CRS | Grid, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    src, dst = _crs_of(source), _crs_of(target)
    if src == dst:
        return x, y
    tx, ty = _transformer(src, dst).transform(x, y)
    tx, ty = np.asarray(tx, dtype=np.float64), np.asarray(ty, dtype=np.float64)
    bad = ~(np.isfinite(tx) & np.isfinite(ty))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InvalidFlow(
            f"{int(bad.sum())} position(s) cannot be transformed from {src.name} to {dst.name}, "
            f"e.g. ({x[k]}, {y[k]}); are the coordinates in the CRS they claim?"
        )
    return tx, ty


@functools.lru_cache(maxsize=32)
def _transformer(source: CRS, target: CRS) -> Transformer:
    return Transformer.from_crs(source, target, always_xy=True)


def _to_grid_axes(
    u: np.ndarray, v: np.ndarray, gx: np.ndarray, gy: np.ndarray, frame: CRS, grid: Grid
) -> tuple[np.ndarray, np.ndarray]:
    """Rotate components along ``frame``'s axes into the grid's, at grid positions ``(gx, gy)``.

    The frame's unit axis vectors are found by stepping a little along each frame axis and
    mapping the step into the grid (a finite-difference Jacobian, normalized per column).
    """
    if frame == _crs_of(grid):
        return u, v
    fx, fy = _transform(grid, frame, gx, gy)
    step = 1e-6 if frame.is_geographic else 0.1  # about 0.1 m either way
    bx, by = _transform(frame, grid, fx, fy)
    axes = []
    for sx, sy in ((step, 0.0), (0.0, step)):
        ex, ey = _transform(frame, grid, fx + sx, fy + sy)
        ex, ey = ex - bx, ey - by
        norm = np.hypot(ex, ey)
        axes.append((ex / norm, ey / norm))
    (e1x, e1y), (e2x, e2y) = axes
    return u * e1x + v * e2x, u * e1y + v * e2y


def _ascending(
    axis: np.ndarray, u: np.ndarray, v: np.ndarray, dim: int, name: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if axis.size < 2 or not np.isfinite(axis).all():
        raise InvalidFlow(f"raster {name} coordinates must be at least 2 finite numbers")
    step = np.diff(axis)
    if np.all(step < 0):
        return axis[::-1], np.flip(u, dim), np.flip(v, dim)
    if not np.all(step > 0):
        raise InvalidFlow(f"raster {name} coordinates are not strictly increasing or decreasing")
    return axis, u, v


def _where(grid: Grid, water: np.ndarray, bad: np.ndarray) -> str:
    """Count, share and location of the first bad water cell, for an error message."""
    rows, cols = np.nonzero(water)
    k = int(np.flatnonzero(bad)[0])
    lon, lat = grid.to_lonlat(grid.xs[cols[k]], grid.ys[rows[k]])
    return (
        f"{int(bad.sum())} of {bad.size} water cells ({bad.mean():.1%}), e.g. cell "
        f"(row {rows[k]}, col {cols[k]}) at lon {float(lon):.5f}, lat {float(lat):.5f}"
    )


def _report_outside(grid: Grid, water: np.ndarray, outside: np.ndarray, what: str) -> None:
    if outside.any():
        raise FlowNotCovered(
            f"{_where(grid, water, outside)} lie outside {what}; the flow data must cover all "
            "the water of the mission"
        )


def _checked(
    grid: Grid, water: np.ndarray, u: np.ndarray, v: np.ndarray, max_speed: float
) -> tuple[np.ndarray, np.ndarray]:
    missing = ~(np.isfinite(u) & np.isfinite(v))
    if missing.any():
        raise FlowNotCovered(
            f"{_where(grid, water, missing)} get no value: the data have missing values "
            "(NaN or fill values) there; the model's land mask may differ from the mission's"
        )
    too_fast = np.hypot(u, v) > max_speed
    if too_fast.any():
        raise InvalidFlow(
            f"{_where(grid, water, too_fast)} get a current faster than {max_speed:g} m/s "
            f"(up to {np.hypot(u, v).max():.3g} m/s); an undeclared fill value or wrong units?"
        )
    out_u, out_v = np.zeros(grid.shape), np.zeros(grid.shape)
    out_u[water], out_v[water] = u, v
    return out_u, out_v
