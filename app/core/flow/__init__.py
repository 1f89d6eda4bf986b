"""Current fields ``w(x) = (u, v)`` on the mission grid, one per tidal window.

Synthetic flow from the channel geometry (:func:`stream_function_flow`, uniform depth or a
depth model, :class:`ChannelDepth`), a uniform current for
tests, the tidal discharge of a window (:class:`TidalDischarge`), and import of real model
output (CSV points, CF NetCDF rasters, UGRID/SCHISM node files) regridded onto the water cells.
Arrays are ``[row, col] = [y, x]``, row 0 south, ``u`` east (x) and ``v`` north (y), m/s.
"""

from app.core.flow.importers import DEFAULT_MAX_BYTES, read_csv_flow, read_netcdf_flow
from app.core.flow.regrid import MAX_SPEED, regrid_points, regrid_raster
from app.core.flow.synthetic import (
    ChannelDepth,
    StreamFlow,
    channel_depth,
    depth_from_points,
    stream_function_flow,
    uniform_flow,
)
from app.core.flow.tide import T_M2, TidalDischarge

__all__ = [
    "DEFAULT_MAX_BYTES",
    "MAX_SPEED",
    "T_M2",
    "ChannelDepth",
    "StreamFlow",
    "TidalDischarge",
    "channel_depth",
    "depth_from_points",
    "read_csv_flow",
    "read_netcdf_flow",
    "regrid_points",
    "regrid_raster",
    "stream_function_flow",
    "uniform_flow",
]
