"""Read currents from model output files onto the water cells of the mission grid.

Three layouts are understood:

* CSV points with a header: ``lon,lat,u,v`` (WGS84 degrees) or ``x,y,u,v`` (metres of the
  grid's CRS, or of ``epsg``); ``u``, ``v`` in m/s along east/north (lon/lat) or along the
  CRS's x/y axes. Scattered points are interpolated linearly on their Delaunay triangulation.
* CF NetCDF rasters: velocity variables found by ``standard_name``
  (``eastward_sea_water_velocity`` / ``northward_sea_water_velocity``, or the ``sea_water_x/y``
  and barotropic variants) or by the names ``u``/``v``; coordinates lon/lat or projected x/y
  with a ``grid_mapping``; 1-D axes are interpolated bilinearly, 2-D (curvilinear) coordinates
  as scattered points.
* Unstructured UGRID / SCHISM node files: values on mesh nodes (``mesh``/``location``
  attributes and the mesh's ``node_coordinates``, or SCHISM's ``SCHISM_hgrid_node_x/y`` and
  ``depthAverageVelX/Y``), interpolated on the Delaunay triangulation of the nodes (which may
  bridge concave coasts; such triangles fall on land cells of a matching mask).

Units must be m/s or cm/s (converted); anything else is rejected. Every water cell must get a
finite current: missing coverage is an error naming how much is missing and where.

Backend choice: xarray reads NetCDF4/HDF5 files through h5netcdf, pure Python over h5py's
wheels (no netCDF-C library to build or ship), and classic NetCDF3 files through scipy, already
a dependency. The file's signature picks the engine, so the result does not depend on which
other backends happen to be installed.

The readers, by format: :mod:`~app.core.flow.csv_points` (CSV, line by line under a point cap)
and :mod:`~app.core.flow.netcdf` (CF rasters and UGRID/SCHISM nodes through xarray), over
:mod:`~app.core.flow.flowfile` (the size limit both enforce); the two entry points are here.
"""

from __future__ import annotations

import os
from datetime import datetime
from pathlib import Path

import numpy as np

from app.core.errors import FlowFileTooLarge, InvalidInput, UnreadableFlowFile
from app.core.flow.csv_points import CSV_BYTES_PER_POINT as CSV_BYTES_PER_POINT
from app.core.flow.csv_points import MAX_CSV_POINTS as MAX_CSV_POINTS
from app.core.flow.csv_points import read_csv as _read_csv
from app.core.flow.flowfile import DEFAULT_MAX_BYTES
from app.core.flow.flowfile import LONLAT as _LONLAT
from app.core.flow.flowfile import file_size as _file_size
from app.core.flow.netcdf import coordinate_crs as _coordinate_crs
from app.core.flow.netcdf import coordinates as _coordinates
from app.core.flow.netcdf import load as _load
from app.core.flow.netcdf import log as log
from app.core.flow.netcdf import open_netcdf as _open_netcdf
from app.core.flow.netcdf import select_time as _select_time
from app.core.flow.netcdf import speed_factor as _speed_factor
from app.core.flow.netcdf import velocity_variables as _velocity_variables
from app.core.flow.regrid import MAX_SPEED, as_crs, regrid_points, regrid_raster
from app.core.grid import Grid

__all__ = ["DEFAULT_MAX_BYTES", "read_csv_flow", "read_netcdf_flow"]


def read_csv_flow(
    path: str | os.PathLike[str],
    grid: Grid,
    water: np.ndarray,
    *,
    epsg: int | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_speed: float = MAX_SPEED,
) -> tuple[np.ndarray, np.ndarray]:
    """Current at scattered points from a CSV file, regridded onto the water cells.

    Parameters
    ----------
    path : str or path-like
        UTF-8 CSV with a header naming ``lon,lat,u,v`` or ``x,y,u,v`` (any order, any case,
        other columns ignored); one point per line; ``u``, ``v`` in m/s.
    grid : Grid
        Mission grid.
    water : ndarray of bool, shape (ny, nx)
        Cells that need a current.
    epsg : int, optional
        CRS of ``x,y`` columns; the grid's CRS by default. Not allowed with ``lon,lat``.
    max_bytes : int
        Largest accepted file size, bytes.
    max_speed : float
        Largest speed accepted in a water cell, m/s (larger means a fill value or bad units).

    Returns
    -------
    u, v : ndarray of float64, shape (ny, nx)
        Current along the grid's x (east) and y (north) axes, m/s; 0 on land.

    Raises
    ------
    FlowFileTooLarge, UnreadableFlowFile, FlowNotCovered, InvalidFlow
        Naming the line, column or cells at fault.
    """
    path = Path(path)
    columns = _read_csv(path, max_bytes)
    if "lon" in columns:
        if epsg is not None:
            raise InvalidInput("epsg applies to x,y columns; lon,lat are always WGS84 degrees")
        x, y, crs = columns["lon"], columns["lat"], _LONLAT
    else:
        x, y = columns["x"], columns["y"]
        crs = as_crs(grid.epsg if epsg is None else epsg)
    return regrid_points(
        grid, water, x, y, columns["u"], columns["v"], crs=crs, max_speed=max_speed
    )


def read_netcdf_flow(
    path: str | os.PathLike[str],
    grid: Grid,
    water: np.ndarray,
    *,
    variables: tuple[str, str] | None = None,
    time: datetime | np.datetime64 | str | None = None,
    time_index: int | None = None,
    epsg: int | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_speed: float = MAX_SPEED,
) -> tuple[np.ndarray, np.ndarray]:
    """Current from a CF NetCDF raster or a UGRID/SCHISM node file, regridded onto the water.

    Parameters
    ----------
    path : str or path-like
        NetCDF4/HDF5 or classic NetCDF3 file.
    grid : Grid
        Mission grid.
    water : ndarray of bool, shape (ny, nx)
        Cells that need a current.
    variables : (str, str), optional
        Names of the u and v variables, when the file has several candidates.
    time : datetime, numpy.datetime64 or ISO 8601 str, optional
        Pick the time step nearest to this instant (naive times are UTC); it must lie within
        the file's time range.
    time_index : int, optional
        Pick this time step instead. A file with several steps needs ``time`` or
        ``time_index``; a file without a time dimension takes neither.
    epsg : int, optional
        CRS of the coordinates, overriding the file's ``grid_mapping``; needed for projected
        x/y coordinates without one.
    max_bytes : int
        Largest accepted file size, and largest decoded size of the chosen u and v, bytes.
    max_speed : float
        Largest speed accepted in a water cell, m/s.

    Returns
    -------
    u, v : ndarray of float64, shape (ny, nx)
        Current along the grid's x (east) and y (north) axes, m/s; 0 on land.

    Raises
    ------
    FlowFileTooLarge, UnreadableFlowFile, InvalidFlowUnits, FlowNotCovered, InvalidFlow
        Naming the variable, dimension or cells at fault.
    """
    path = Path(path)
    size = _file_size(path, max_bytes)
    with _open_netcdf(path, size, max_bytes) as ds:
        u_da, v_da = _velocity_variables(ds, variables)
        u_da = _select_time(u_da, time, time_index)
        v_da = _select_time(v_da, time, time_index)
        if u_da.dims != v_da.dims:
            raise UnreadableFlowFile(
                f"{u_da.name} has dimensions {u_da.dims} but {v_da.name} has {v_da.dims}"
            )
        decoded = 2 * 8 * u_da.size
        if decoded > max_bytes:
            raise FlowFileTooLarge(
                f"{u_da.name} and {v_da.name} decode to {decoded:,} bytes, more than the "
                f"limit of {max_bytes:,}; crop the file to the mission area"
            )
        x_da, y_da, geographic = _coordinates(ds, u_da)
        crs = _coordinate_crs(ds, u_da, x_da, geographic, epsg)
        eastward = "eastward" in str(u_da.attrs.get("standard_name", ""))
        frame = _LONLAT if eastward else crs
        u_factor, v_factor = _speed_factor(u_da), _speed_factor(v_da)
        u, v = _load(u_da, path) * u_factor, _load(v_da, path) * v_factor
        if x_da.ndim == 1 and u.ndim == 2:
            if x_da.dims[0] == u_da.dims[0]:
                u, v = u.T, v.T
            return regrid_raster(
                grid, water, _load(x_da, path), _load(y_da, path), u, v,
                crs=crs, frame=frame, max_speed=max_speed,
            )  # fmt: skip
        x = _load(x_da.broadcast_like(u_da).transpose(*u_da.dims), path)
        y = _load(y_da.broadcast_like(u_da).transpose(*u_da.dims), path)
        return regrid_points(grid, water, x, y, u, v, crs=crs, frame=frame, max_speed=max_speed)
