"""The planner's map queries on a mission and its decoded policies: flow arrows, the policy
readout at a point and the feasibility report's failing cells (:mod:`app.core.planner`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pyproj
import shapely

from app.core.errors import InvalidInput
from app.core.geometry import parse_outline, project, rasterize
from app.core.grid import Grid
from app.core.mission import Mission, TidalWindow, reach_cells
from app.core.onboard import OnboardPolicy, grid_to_true_bearing, utm_forward

__all__ = [
    "DECIMALS",
    "MAX_FAILING_POINTS",
    "failing_cells",
    "flow_arrows",
    "grid_of",
    "point_readout",
    "water_cells",
]


MAX_FAILING_POINTS = 5000
"""Most failing cells :func:`failing_cells` lists (the summary always has the full count)."""


DECIMALS = 7  # lon/lat digits out (about a centimetre)


def grid_of(policy: OnboardPolicy) -> Grid:
    """The mission grid a decoded policy file was built on."""
    g = policy.meta.grid
    return Grid(g.epsg, g.x0, g.y0, g.dx, g.dy, g.nx, g.ny)


def water_cells(mission: Mission) -> np.ndarray:
    """Water cells inside the modelled reach, shape (ny, nx)."""
    return rasterize(mission.geometry.water, mission.grid) & reach_cells(
        mission.grid, mission.reach
    )


def _true_components(
    lon: np.ndarray, lat: np.ndarray, u: np.ndarray, v: np.ndarray, epsg: int
) -> tuple[np.ndarray, np.ndarray]:
    """Grid-axis vectors → true east/north components (rotation by the meridian convergence;
    the length is kept)."""
    if lon.size == 0:
        return u, v
    gamma = np.radians(
        np.asarray(pyproj.Proj(f"EPSG:{epsg}").get_factors(lon, lat).meridian_convergence)
    )
    cos, sin = np.cos(gamma), np.sin(gamma)
    return u * cos + v * sin, v * cos - u * sin


def _stride(water: np.ndarray, max_arrows: int) -> tuple[int, np.ndarray, np.ndarray]:
    """The smallest stride whose regular subgrid (offset half a stride) has at most
    ``max_arrows`` water cells, and those cells' rows and columns."""
    count = int(water.sum())
    stride = max(1, math.isqrt(max(count // max_arrows, 1)))
    while True:
        offset = stride // 2
        sub = water[offset::stride, offset::stride]
        if sub.sum() <= max_arrows:
            rows, cols = np.nonzero(sub)
            return stride, rows * stride + offset, cols * stride + offset
        stride += 1


def flow_arrows(mission: Mission, window: TidalWindow, *, max_arrows: int) -> dict[str, Any]:
    """The window's current as GeoJSON Points on a coarse regular subgrid of the water.

    Parameters
    ----------
    mission : Mission
        Geometry and grid.
    window : TidalWindow
        Its steady current ``(u, v)``, m/s, grid axes.
    max_arrows : int
        At most this many points (≥ 1): the stride is the smallest that keeps the water
        cells of the subgrid within it.

    Returns
    -------
    dict
        A FeatureCollection of Points at cell centres (lon/lat) with ``u``, ``v`` (true
        east/north, m/s), ``speed`` (m/s) and ``bearing_deg`` (where the water goes, degrees
        clockwise from true north; None in still water); the collection carries ``stride``
        (cells) and ``spacing_m`` between arrows.
    """
    if isinstance(max_arrows, bool) or not isinstance(max_arrows, int) or max_arrows < 1:
        raise InvalidInput(f"max_arrows must be a whole number ≥ 1, got {max_arrows!r}")
    grid = mission.grid
    stride, rows, cols = _stride(water_cells(mission), max_arrows)
    x, y = grid.xs[cols], grid.ys[rows]
    lon, lat = grid.to_lonlat(x, y)
    u_grid, v_grid = window.u[rows, cols], window.v[rows, cols]
    east, north = _true_components(np.asarray(lon), np.asarray(lat), u_grid, v_grid, grid.epsg)
    speed = np.hypot(u_grid, v_grid)
    bearing = np.degrees(np.arctan2(east, north)) % 360.0
    features = [
        {
            "type": "Feature",
            "geometry": {
                "type": "Point",
                "coordinates": [round(float(lon[k]), DECIMALS), round(float(lat[k]), DECIMALS)],
            },
            "properties": {
                "u": float(east[k]),
                "v": float(north[k]),
                "speed": float(speed[k]),
                "bearing_deg": float(bearing[k]) if speed[k] > 0 else None,
            },
        }
        for k in range(rows.size)
    ]
    return {
        "type": "FeatureCollection",
        "stride": stride,
        "spacing_m": stride * grid.dx,
        "features": features,
    }


def _time(value: float) -> float | None:
    return None if math.isinf(value) else value


def point_readout(policy: OnboardPolicy, lon: float, lat: float) -> dict[str, Any]:
    """What a policy says at a WGS84 point, for the map's hover readout.

    ``v_shore_s``, ``v_center_s`` and ``heading_deg`` are those of the nearest cell (the
    decoded file's arrays, as the heatmaps draw them): seconds, None where infinite (never
    pushed ashore / centre unreachable) or outside the grid; the heading as a compass bearing
    (true north), None where the cell has none. ``in_danger`` and ``in_target`` are the
    on-board controller's own tests at the exact point (bilinear and conservative: outside
    the grid a drifter is in danger). ``cell`` is ``[row, col]`` or None.
    """
    for name, value, limit in (("lon", lon, 180.0), ("lat", lat, 90.0)):
        if not isinstance(value, int | float) or not math.isfinite(value) or abs(value) > limit:
            raise InvalidInput(f"{name} must be a finite number within ±{limit:g}°, got {value!r}")
    grid = policy.meta.grid
    try:
        x, y = utm_forward(lon, lat, grid.epsg)
    except (ValueError, ZeroDivisionError, OverflowError):
        x = y = math.nan
    out: dict[str, Any] = {
        "inside_grid": False, "cell": None, "v_shore_s": None, "v_center_s": None,
        "heading_deg": None, "in_danger": True, "in_target": False,
    }  # fmt: skip
    if not (math.isfinite(x) and math.isfinite(y)):
        return out
    out["in_danger"] = policy.in_danger(x, y)
    out["in_target"] = policy.in_target(x, y)
    col = round((x - grid.x0) / grid.dx)
    row = round((y - grid.y0) / grid.dy)
    if not (0 <= row < grid.ny and 0 <= col < grid.nx):
        return out
    heading = policy.cell_heading(row, col)
    out.update(
        inside_grid=True,
        cell=[row, col],
        v_shore_s=_time(policy.cell_v_shore(row, col)),
        v_center_s=_time(policy.cell_v_center(row, col)),
        heading_deg=None
        if heading is None
        else grid_to_true_bearing(heading[0], heading[1], lon, lat, grid.epsg),
    )
    return out


def failing_cells(
    policy: OnboardPolicy, contours: Mapping[str, Any], *, limit: int = MAX_FAILING_POINTS
) -> tuple[dict[str, Any], bool]:
    """The feasibility report's failing cells as GeoJSON Points (cell centres, lon/lat).

    They are read back from the policy's stored contours (the ``infeasible`` outline,
    :meth:`~app.core.policy.Policy.contours`): that outline is the 0.5 level of the failing
    mask, so a cell centre lies strictly inside it exactly when the cell fails. Each point
    carries ``row``, ``col``, ``v_shore_s``, ``v_center_s`` (decoded file; None = ∞) and
    ``deficit_s`` = ``V_center − center_s − V_shore`` (None when the centre is unreachable).

    Returns the FeatureCollection (at most ``limit`` points, row-major) and whether it was cut.
    """
    grid = grid_of(policy)
    outlines = [
        parse_outline(f["geometry"], name="infeasible outline")
        for f in contours.get("features", [])
        if (f.get("properties") or {}).get("role") == "infeasible"
        and (f.get("geometry") or {}).get("coordinates")
    ]
    features: list[dict[str, Any]] = []
    if not outlines:
        return {"type": "FeatureCollection", "features": features}, False
    area = project(shapely.union_all(outlines), grid.epsg)
    xmin, ymin, xmax, ymax = area.bounds
    c0 = max(0, math.floor((xmin - grid.x0) / grid.dx))
    c1 = min(grid.nx - 1, math.ceil((xmax - grid.x0) / grid.dx))
    r0 = max(0, math.floor((ymin - grid.y0) / grid.dy))
    r1 = min(grid.ny - 1, math.ceil((ymax - grid.y0) / grid.dy))
    cols, rows = np.meshgrid(np.arange(c0, c1 + 1), np.arange(r0, r1 + 1))
    x, y = grid.x0 + cols * grid.dx, grid.y0 + rows * grid.dy
    inside = shapely.contains_xy(area, x, y)
    rows, cols = rows[inside], cols[inside]
    cut = rows.size > limit
    rows, cols = rows[:limit], cols[:limit]
    lon, lat = grid.to_lonlat(grid.x0 + cols * grid.dx, grid.y0 + rows * grid.dy)
    center_s = policy.meta.center_s
    for k in range(rows.size):
        j, i = int(rows[k]), int(cols[k])
        shore, center = policy.cell_v_shore(j, i), policy.cell_v_center(j, i)
        deficit = center - center_s - shore
        features.append(
            {
                "type": "Feature",
                "geometry": {
                    "type": "Point",
                    "coordinates": [
                        round(float(lon[k]), DECIMALS),
                        round(float(lat[k]), DECIMALS),
                    ],
                },
                "properties": {
                    "row": j,
                    "col": i,
                    "v_shore_s": _time(shore),
                    "v_center_s": _time(center),
                    "deficit_s": _time(deficit),
                },
            }
        )
    return {"type": "FeatureCollection", "features": features}, cut
