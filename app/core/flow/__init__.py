"""Current fields ``w(x) = (u, v)`` on the mission grid, one per tidal window.

Synthetic flow from the channel geometry (:func:`stream_function_flow`), a uniform current for
tests, the tidal discharge of a window (:class:`TidalDischarge`), and import of real model
output (CSV points, CF NetCDF rasters, UGRID/SCHISM node files) regridded onto the water cells.
Arrays are ``[row, col] = [y, x]``, row 0 south, ``u`` east (x) and ``v`` north (y), m/s.
"""

from app.core.flow.importers import DEFAULT_MAX_BYTES, read_csv_flow, read_netcdf_flow
from app.core.flow.regrid import MAX_SPEED, regrid_points, regrid_raster
from app.core.flow.synthetic import StreamFlow, stream_function_flow, uniform_flow
from app.core.flow.tide import T_M2, TidalDischarge

__all__ = [
    "DEFAULT_MAX_BYTES",
    "MAX_SPEED",
    "T_M2",
    "StreamFlow",
    "TidalDischarge",
    "read_csv_flow",
    "read_netcdf_flow",
    "regrid_points",
    "regrid_raster",
    "stream_function_flow",
    "uniform_flow",
]
