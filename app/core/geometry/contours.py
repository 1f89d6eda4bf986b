"""Fields out as GeoJSON in lon/lat: iso-lines, sublevel areas and mask outlines.

contourpy is the marching-squares engine matplotlib uses, available without matplotlib: it
resolves saddle cells consistently, skips masked (NaN) cells, and assembles filled contours
into outer rings with their holes, which is what GeoJSON polygons need. Writing that here
would be a few hundred lines of fiddly code for no gain.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import contourpy
import numpy as np

from app.core.errors import InvalidArray, InvalidInput
from app.core.grid import Grid

__all__ = ["contour_lines", "mask_outline", "sublevel_polygons"]

_COORDINATE_DECIMALS = 7  # about 1 cm in lon/lat


def contour_lines(
    field: np.ndarray,
    grid: Grid,
    levels: float | Sequence[float],
    *,
    properties: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Iso-lines ``field == level`` as GeoJSON in lon/lat, e.g. the ``V_center = 8 s`` line.

    Parameters
    ----------
    field : ndarray, shape (ny, nx)
        Values at cell centres; non-finite cells (NaN, ``inf`` = unreachable) are left out,
        so lines stop at them.
    grid : Grid
    levels : float or sequence of float
        One Feature per level.
    properties : mapping, optional
        Added to every Feature's properties (besides ``level``).

    Returns
    -------
    dict
        A FeatureCollection of MultiLineString Features (empty coordinates if a level is not
        crossed); closed lines repeat their first position.
    """
    generator = _contour_generator(grid.check_field(field), grid.xs, grid.ys)
    features = []
    for level in _levels(levels):
        lines = generator.lines(level)
        geometry = {"type": "MultiLineString", "coordinates": _lonlat_rings(lines, grid)}
        features.append(_feature(geometry, level, properties))
    return {"type": "FeatureCollection", "features": features}


def sublevel_polygons(
    field: np.ndarray,
    grid: Grid,
    level: float,
    *,
    properties: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The area ``field <= level`` as a GeoJSON MultiPolygon in lon/lat.

    For example ``L = {V_center <= 8 s}`` or ``{V_shore <= 300 s}``. Exteriors wind
    counter-clockwise and holes clockwise (RFC 7946 §3.1.6). Non-finite cells are left out.

    Returns
    -------
    dict
        A FeatureCollection with one MultiPolygon Feature (``properties.level`` = ``level``).
    """
    if np.ndim(level) != 0:
        raise InvalidInput(f"sublevel_polygons takes one level, got {level!r}")
    (level,) = _levels(level)
    field = grid.check_field(field)
    return _filled(field, grid.xs, grid.ys, grid, -np.inf, level, level, properties)


def mask_outline(
    mask: np.ndarray, grid: Grid, *, properties: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Outline of the True cells of a mask, as a GeoJSON MultiPolygon in lon/lat.

    The outline runs along the cell edges between True and False cells (corners are cut
    diagonally, as marching squares does) and along the grid's outer edge where the mask
    touches it.

    Returns
    -------
    dict
        A FeatureCollection with one MultiPolygon Feature.
    """
    mask = np.asarray(mask)
    if mask.shape != grid.shape or mask.dtype != bool:
        raise InvalidArray(
            f"mask must be a bool array of the grid's shape {grid.shape}, got {mask.dtype} "
            f"{mask.shape}"
        )
    # A ring of False cells one cell beyond the grid closes the outline on the outer edge.
    padded = np.pad(mask.astype(np.float64), 1)
    xs = grid.x0 + grid.dx * np.arange(-1, grid.nx + 1)
    ys = grid.y0 + grid.dy * np.arange(-1, grid.ny + 1)
    return _filled(padded, xs, ys, grid, 0.5, np.inf, None, properties)


def _filled(
    z: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    grid: Grid,
    lower: float,
    upper: float,
    level: float | None,
    properties: Mapping[str, Any] | None,
) -> dict[str, Any]:
    points, offsets = _contour_generator(z, xs, ys).filled(lower, upper)
    polygons = []
    for pts, offs in zip(points, offsets, strict=True):
        rings = [pts[offs[k] : offs[k + 1]] for k in range(len(offs) - 1)]
        polygons.append(_lonlat_rings(rings, grid))
    geometry = {"type": "MultiPolygon", "coordinates": polygons}
    return {"type": "FeatureCollection", "features": [_feature(geometry, level, properties)]}


def _contour_generator(z: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> contourpy.ContourGenerator:
    return contourpy.contour_generator(
        xs,
        ys,
        np.ma.masked_invalid(z),
        name="serial",
        line_type=contourpy.LineType.Separate,
        fill_type=contourpy.FillType.OuterOffset,
    )


def _lonlat_rings(rings: Sequence[np.ndarray], grid: Grid) -> list[list[list[float]]]:
    """Lists of [lon, lat] positions (rounded to ~1 cm) of point arrays in grid metres."""
    if not rings:
        return []
    xy = np.concatenate(rings)
    lon, lat = grid.to_lonlat(xy[:, 0], xy[:, 1])
    lonlat = np.round(np.column_stack([lon, lat]), _COORDINATE_DECIMALS)
    ends = np.cumsum([len(r) for r in rings])[:-1]
    return [part.tolist() for part in np.split(lonlat, ends)]


def _feature(
    geometry: dict[str, Any], level: float | None, properties: Mapping[str, Any] | None
) -> dict[str, Any]:
    props: dict[str, Any] = {} if level is None else {"level": level}
    props.update(properties or {})
    return {"type": "Feature", "geometry": geometry, "properties": props}


def _levels(levels: float | Sequence[float]) -> list[float]:
    values = [levels] if np.ndim(levels) == 0 else list(np.ravel(levels))
    out = []
    for value in values:
        if isinstance(value, str | bytes):
            raise InvalidInput(f"a contour level must be a number, got {value!r}")
        try:
            level = float(value)
        except (TypeError, ValueError):
            raise InvalidInput(f"a contour level must be a number, got {value!r}") from None
        if not math.isfinite(level):
            raise InvalidInput(f"a contour level must be finite, got {level}")
        out.append(level)
    if not out:
        raise InvalidInput("no contour level given")
    return out
