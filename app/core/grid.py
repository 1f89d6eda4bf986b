"""The mission grid: a regular raster in a projected metric CRS, and its georeference.

Every field of a mission (masks, signed distances, currents, MTTR values, headings) lives on one
:class:`Grid`. Cell centres are at ``x = x0 + i*dx``, ``y = y0 + j*dy`` in metres of a UTM zone;
arrays are indexed ``a[j, i]`` (``[row, col] = [y, x]``) with row 0 the southern-most row.
WGS84 lon/lat appears only at the edges (GeoJSON in, GeoJSON and telemetry out), so this module
owns the two conversions and caches the pyproj transformers they need.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError

from app.core._bilinear_kernel import bilinear_stacked
from app.core.checks import parse_spacing
from app.core.errors import GridTooLarge, InvalidArray, InvalidGrid, InvalidInput

__all__ = [
    "MAX_GRID_CELLS",
    "WGS84_EPSG",
    "Grid",
    "lonlat_to_xy",
    "utm_epsg_for",
    "xy_to_lonlat",
]

WGS84_EPSG = 4326
MAX_GRID_CELLS = 1_000_000_000
"""Absolute ceiling on ``nx * ny``: one float64 field of that size already takes 8 GB."""

_UTM_SOUTH_LIMIT = -80.0
_UTM_NORTH_LIMIT = 84.0
# Slack, in cells, before a point on the outermost cell centres counts as outside.
_EDGE_SLACK = 1e-9
# Slack, in cells, before a bound just past a cell edge (projection round-off of an edge drawn
# on it) adds a whole row or column to a covering grid.
_SNAP_SLACK = 1e-6


@dataclass(frozen=True)
class Grid:
    """A regular grid of cell centres in a projected CRS whose unit is the metre.

    Attributes
    ----------
    epsg : int
        EPSG code of the projected CRS, e.g. 32610 for UTM zone 10N.
    x0, y0 : float
        Centre of cell ``[0, 0]`` (south-west corner cell), metres.
    dx, dy : float
        Cell size along x (columns) and y (rows), metres, > 0.
    nx, ny : int
        Number of columns and rows, each at least 2.

    Raises
    ------
    InvalidGrid, InvalidSpacing
        On construction, naming the parameter that is unusable.
    """

    epsg: int
    x0: float
    y0: float
    dx: float
    dy: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        epsg = _int_param(self.epsg, "epsg")
        _projected_crs(epsg)
        dx, dy = parse_spacing((self.dx, self.dy))
        nx, ny = _int_param(self.nx, "nx"), _int_param(self.ny, "ny")
        if nx < 2 or ny < 2:
            raise InvalidGrid(
                f"a grid needs at least 2 cells along each axis, got nx={nx}, ny={ny}"
            )
        if nx * ny > MAX_GRID_CELLS:
            raise InvalidGrid(
                f"a grid of {nx} × {ny} cells exceeds the absolute ceiling of "
                f"{MAX_GRID_CELLS:,} cells"
            )
        for name in ("x0", "y0"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise InvalidGrid(f"{name} must be a number of metres, got {value!r}") from None
            if not math.isfinite(value):
                raise InvalidGrid(f"{name} must be a finite number of metres, got {value}")
            object.__setattr__(self, name, value)
        for name, value in (("epsg", epsg), ("dx", dx), ("dy", dy), ("nx", nx), ("ny", ny)):
            object.__setattr__(self, name, value)

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``: the shape of every field on this grid."""
        return (self.ny, self.nx)

    @property
    def size(self) -> int:
        """Number of cells, ``nx * ny``."""
        return self.nx * self.ny

    @property
    def spacing(self) -> tuple[float, float]:
        """``(dx, dy)`` in metres, as the solvers take it."""
        return (self.dx, self.dy)

    @property
    def xs(self) -> np.ndarray:
        """Cell-centre x coordinates, shape (nx,), metres, increasing (west to east)."""
        return self.x0 + self.dx * np.arange(self.nx)

    @property
    def ys(self) -> np.ndarray:
        """Cell-centre y coordinates, shape (ny,), metres, increasing (south to north)."""
        return self.y0 + self.dy * np.arange(self.ny)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the outer cell edges, metres."""
        return (
            self.x0 - 0.5 * self.dx,
            self.y0 - 0.5 * self.dy,
            self.x0 + (self.nx - 0.5) * self.dx,
            self.y0 + (self.ny - 0.5) * self.dy,
        )

    def meshgrid(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates ``(X, Y)``, each of shape (ny, nx), metres."""
        return np.meshgrid(self.xs, self.ys)

    def to_lonlat(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 ``(lon, lat)`` in degrees of grid coordinates ``(x, y)`` in metres.

        Inputs broadcast together; outputs are float64 arrays of the broadcast shape.
        """
        return xy_to_lonlat(x, y, self.epsg)

    def from_lonlat(self, lon: np.ndarray, lat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Grid coordinates ``(x, y)`` in metres of WGS84 ``(lon, lat)`` in degrees.

        Inputs broadcast together; outputs are float64 arrays of the broadcast shape.
        """
        return lonlat_to_xy(lon, lat, self.epsg)

    def fractional_index(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(row, col)`` as floats: cell centre ``[j, i]`` is at exactly ``(j, i)``.

        Parameters
        ----------
        x, y : array_like
            Coordinates in metres; they broadcast together.

        Returns
        -------
        row, col : ndarray of float64
            Of the broadcast shape; values outside ``[0, ny-1]`` × ``[0, nx-1]`` lie beyond the
            outermost cell centres.
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        return (y - self.y0) / self.dy, (x - self.x0) / self.dx

    def interpolate(self, field: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of a cell-centre field at points ``(x, y)``.

        Exact for fields of the form ``a + b*x + c*y + d*x*y``. Points outside the rectangle
        spanned by the outermost cell centres get NaN: there is no data to interpolate from,
        and extrapolating a current or a time would invent it.

        Parameters
        ----------
        field : ndarray, shape (ny, nx)
            Values at cell centres (NaN propagates to the points that use it).
        x, y : array_like
            Query coordinates in metres; they broadcast together.

        Returns
        -------
        ndarray of float64
            Of the broadcast shape of ``x`` and ``y``.
        """
        field = self.check_field(field)
        return self.interpolate_stacked(field[..., None], x, y)[..., 0]

    def interpolate_stacked(self, fields: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`interpolate` of ``k`` fields stacked as ``(ny, nx, k)`` at once (one index
        computation for all; the same arithmetic per field): shape ``broadcast(x, y) + (k,)``.
        The caller checks the fields (a simulation step stacks both current components)."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        if x.shape != y.shape:
            x, y = np.broadcast_arrays(x, y)
        out = np.empty((x.size, fields.shape[-1]))
        bilinear_stacked(
            fields, x.ravel(), y.ravel(), (self.x0, self.y0, self.dx, self.dy), _EDGE_SLACK, out
        )
        return out.reshape((*x.shape, fields.shape[-1]))

    def check_field(self, field: np.ndarray, name: str = "field") -> np.ndarray:
        """``field`` as float64 after checking it is a real array of shape (ny, nx).

        Raises :class:`InvalidArray` naming ``name`` otherwise.
        """
        field = np.asarray(field)
        if field.shape != self.shape:
            raise InvalidArray(
                f"{name} has shape {field.shape} but the grid has shape {self.shape}"
            )
        if not (np.issubdtype(field.dtype, np.floating) or np.issubdtype(field.dtype, np.integer)):
            raise InvalidArray(f"{name} must hold real numbers, got dtype {field.dtype}")
        return field.astype(np.float64, copy=False)

    @classmethod
    def covering(
        cls,
        bounds_xy: tuple[float, float, float, float],
        resolution: float | tuple[float, float],
        padding: float,
        epsg: int,
        *,
        max_cells: int | None = None,
    ) -> Grid:
        """The grid whose cells cover ``bounds_xy`` grown by ``padding`` on every side.

        Cell edges fall on whole multiples of the resolution, so two grids of the same CRS and
        resolution share their cells wherever they overlap (results of one mission at one
        resolution stay comparable when its outline is edited).

        Parameters
        ----------
        bounds_xy : (xmin, ymin, xmax, ymax)
            Area to cover, metres in the CRS ``epsg``.
        resolution : float or (float, float)
            ``dx`` or ``(dx, dy)``, metres.
        padding : float
            Margin added on every side, metres, >= 0.
        epsg : int
            Projected metric CRS of the bounds and the grid.
        max_cells : int, optional
            Largest acceptable ``nx * ny`` (the caller's configured limit).

        Raises
        ------
        GridTooLarge
            The grid would have more than ``max_cells`` cells; the message suggests the
            coarsest resolution that would fit.
        InvalidGrid, InvalidSpacing
            Bounds, padding, resolution or CRS are unusable.
        """
        dx, dy = parse_spacing(resolution)
        xmin, ymin, xmax, ymax = _bounds(bounds_xy)
        try:
            pad = float(padding)
        except (TypeError, ValueError):
            raise InvalidGrid(f"padding must be a number of metres, got {padding!r}") from None
        if not (math.isfinite(pad) and pad >= 0):
            raise InvalidGrid(f"padding must be a finite number >= 0 m, got {pad}")
        left = math.floor((xmin - pad) / dx + _SNAP_SLACK)
        right = math.ceil((xmax + pad) / dx - _SNAP_SLACK)
        bottom = math.floor((ymin - pad) / dy + _SNAP_SLACK)
        top = math.ceil((ymax + pad) / dy - _SNAP_SLACK)
        nx, ny = max(right - left, 2), max(top - bottom, 2)
        if max_cells is not None:
            limit = _int_param(max_cells, "max_cells")
            if limit < 4:
                raise InvalidGrid(f"max_cells must be at least 4, got {limit}")
            if nx * ny > limit:
                coarsest = max(dx, dy) * math.sqrt(nx * ny / limit)
                raise GridTooLarge(
                    f"a grid of {nx} × {ny} = {nx * ny:,} cells at {dx:g} × {dy:g} m exceeds the "
                    f"limit of {limit:,} cells; use a resolution of about {coarsest:.3g} m or "
                    "coarser, or a smaller area"
                )
        return cls(epsg, (left + 0.5) * dx, (bottom + 0.5) * dy, dx, dy, nx, ny)


def utm_epsg_for(lon: float, lat: float) -> int:
    """EPSG code of the WGS84 UTM zone containing ``(lon, lat)``: 326zz north, 327zz south.

    Zones are the regular 6° bands (``zone = floor((lon + 180) / 6) + 1``, lon = 180 in zone
    60); the equator belongs to the north. These are the areas of use of EPSG:32601–32760.

    Raises
    ------
    InvalidInput
        The position is not finite, out of range, or beyond UTM's 80°S–84°N.
    """
    lon, lat = _lonlat_scalar(lon, lat)
    if not _UTM_SOUTH_LIMIT <= lat <= _UTM_NORTH_LIMIT:
        raise InvalidInput(
            f"latitude {lat} is outside UTM's coverage ({_UTM_SOUTH_LIMIT}° to "
            f"{_UTM_NORTH_LIMIT}°); polar missions are not supported"
        )
    zone = min(int((lon + 180.0) // 6.0) + 1, 60)
    return (32600 if lat >= 0.0 else 32700) + zone


def lonlat_to_xy(lon: np.ndarray, lat: np.ndarray, epsg: int) -> tuple[np.ndarray, np.ndarray]:
    """Project WGS84 ``(lon, lat)`` in degrees to ``(x, y)`` metres of ``epsg``.

    Raises :class:`InvalidInput` naming the first position that is not finite or out of range.
    """
    lon, lat = _coordinate_arrays(lon, lat, "lon", "lat")
    bad = ~((np.abs(lon) <= 180.0) & (np.abs(lat) <= 90.0))
    if bad.any():
        k = int(np.flatnonzero(bad.ravel())[0])
        raise InvalidInput(
            f"position {k} (lon {lon.ravel()[k]}, lat {lat.ravel()[k]}) is outside "
            "lon [-180, 180], lat [-90, 90]"
        )
    _projected_crs(epsg)
    x, y = _transformer(WGS84_EPSG, epsg).transform(lon, lat)
    return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)


def xy_to_lonlat(x: np.ndarray, y: np.ndarray, epsg: int) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 ``(lon, lat)`` in degrees of ``(x, y)`` metres of ``epsg``.

    Raises :class:`InvalidInput` naming the first position that is not finite.
    """
    x, y = _coordinate_arrays(x, y, "x", "y")
    _projected_crs(epsg)
    lon, lat = _transformer(epsg, WGS84_EPSG).transform(x, y)
    return np.asarray(lon, dtype=np.float64), np.asarray(lat, dtype=np.float64)


@functools.lru_cache(maxsize=64)
def _projected_crs(epsg: int) -> CRS:
    try:
        crs = CRS.from_epsg(epsg)
    except CRSError:
        raise InvalidGrid(f"EPSG:{epsg} is not a coordinate reference system PROJ knows") from None
    if not crs.is_projected:
        raise InvalidGrid(f"EPSG:{epsg} ({crs.name}) is not projected; the grid needs metres")
    units = {axis.unit_name for axis in crs.axis_info}
    if units != {"metre"}:
        raise InvalidGrid(f"EPSG:{epsg} ({crs.name}) is in {sorted(units)}, not metres")
    return crs


@functools.lru_cache(maxsize=64)
def _transformer(source: int, target: int) -> Transformer:
    # Transformer objects are thread-safe since pyproj 3.1, so one cached instance serves all.
    return Transformer.from_crs(source, target, always_xy=True)


def _coordinate_arrays(
    a: np.ndarray, b: np.ndarray, name_a: str, name_b: str
) -> tuple[np.ndarray, np.ndarray]:
    try:
        a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    except (TypeError, ValueError):
        raise InvalidInput(f"{name_a} and {name_b} must be numbers of matching shape") from None
    bad = ~(np.isfinite(a) & np.isfinite(b))
    if bad.any():
        k = int(np.flatnonzero(bad.ravel())[0])
        raise InvalidInput(
            f"position {k} ({name_a} {a.ravel()[k]}, {name_b} {b.ravel()[k]}) is not finite"
        )
    return a, b


def _lonlat_scalar(lon: float, lat: float) -> tuple[float, float]:
    try:
        lon, lat = float(lon), float(lat)
    except (TypeError, ValueError):
        raise InvalidInput(
            f"lon and lat must be numbers of degrees, got {lon!r}, {lat!r}"
        ) from None
    if not (math.isfinite(lon) and -180.0 <= lon <= 180.0):
        raise InvalidInput(f"longitude must be a finite number in [-180, 180], got {lon}")
    if not (math.isfinite(lat) and -90.0 <= lat <= 90.0):
        raise InvalidInput(f"latitude must be a finite number in [-90, 90], got {lat}")
    return lon, lat


def _int_param(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InvalidGrid(f"{name} must be an integer, got {value!r}")
    return int(value)


def _bounds(bounds_xy: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    try:
        values = tuple(float(b) for b in bounds_xy)
    except (TypeError, ValueError):
        raise InvalidGrid(
            f"bounds must be four numbers (xmin, ymin, xmax, ymax) in metres, got {bounds_xy!r}"
        ) from None
    if len(values) != 4 or not all(math.isfinite(b) for b in values):
        raise InvalidGrid(
            f"bounds must be four finite numbers (xmin, ymin, xmax, ymax), got {bounds_xy!r}"
        )
    xmin, ymin, xmax, ymax = values
    if xmin > xmax or ymin > ymax:
        raise InvalidGrid(
            f"bounds are inverted: xmin {xmin} > xmax {xmax} or ymin {ymin} > ymax {ymax}"
        )
    return values
