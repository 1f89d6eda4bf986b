"""NetCDF flow files: CF rasters and UGRID/SCHISM node files opened through xarray (engine by
signature, declared sizes checked first), the velocity variables, time step, coordinates, CRS
and units found (:func:`~app.core.flow.importers.read_netcdf_flow` regrids them)."""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pyproj import CRS
from pyproj.exceptions import CRSError

from app.core.errors import (
    FlowFileTooLarge,
    InvalidFlow,
    InvalidFlowUnits,
    InvalidInput,
    UnreadableFlowFile,
)
from app.core.flow.flowfile import DEFAULT_MAX_BYTES, LONLAT
from app.core.flow.regrid import as_crs

if TYPE_CHECKING:
    import xarray as xr

# The logger keeps the name it had before the readers left app.core.flow.importers.
log = logging.getLogger("app.core.flow.importers")

__all__ = [
    "coordinate_crs",
    "coordinates",
    "load",
    "open_netcdf",
    "select_time",
    "speed_factor",
    "velocity_variables",
]


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


_NETCDF3_SIGNATURE = b"CDF"


# (u, v) standard names, most specific first; "eastward" components are along true east/north.
_STANDARD_NAMES = (
    ("eastward_sea_water_velocity", "northward_sea_water_velocity"),
    ("barotropic_eastward_sea_water_velocity", "barotropic_northward_sea_water_velocity"),
    ("sea_water_x_velocity", "sea_water_y_velocity"),
    ("barotropic_sea_water_x_velocity", "barotropic_sea_water_y_velocity"),
)


_VARIABLE_NAMES = (("u", "v"), ("depthaveragevelx", "depthaveragevely"))


_SPEED_UNITS = {"m/s": 1.0, "ms-1": 1.0, "cm/s": 0.01, "cms-1": 0.01}


_GEOGRAPHIC_UNITS = {"degrees_east", "degree_east", "degrees_e", "degree_e", "degreese"}


_GEOGRAPHIC_UNITS_Y = {"degrees_north", "degree_north", "degrees_n", "degree_n", "degreesn"}


def _check_declared_sizes(path: Path, max_bytes: int) -> None:
    """Refuse an HDF5 (NetCDF4) file whose variables would decompress to more than
    ``max_bytes`` before anything is decompressed: xarray reads every dimension coordinate
    when it opens a file, so a few kilobytes of zlib-compressed (or never written, fill-value)
    chunks could otherwise become gigabytes. Each variable must fit the limit, and the 1-D
    ones (those xarray loads at once) together too. Classic NetCDF has no compression: its
    data cannot outgrow the file, whose size is checked already."""
    import h5py

    sizes: dict[str, tuple[int, tuple[int, ...], str]] = {}

    def visit(name: str, item: object) -> None:
        if isinstance(item, h5py.Dataset):
            sizes[name] = (int(item.size) * item.dtype.itemsize, item.shape, str(item.dtype))

    try:
        with h5py.File(path, "r") as f:
            f.visititems(visit)
    except Exception as exc:  # h5py raises many types for corrupt files
        raise _damaged(path, exc, "its NetCDF4 (HDF5) structure cannot be read") from None
    for name, (decoded, shape, dtype) in sizes.items():
        if decoded > max_bytes:
            raise FlowFileTooLarge(
                f"{path.name!r}: variable {name!r} ({dtype}, shape {shape}) decompresses to "
                f"{decoded:,} bytes, more than the limit of {max_bytes:,}; crop the file to "
                "the mission area"
            )
    axes = sum(decoded for decoded, shape, _ in sizes.values() if len(shape) <= 1)
    if axes > max_bytes:
        raise FlowFileTooLarge(
            f"{path.name!r}: its 1-D variables decompress to {axes:,} bytes together, more "
            f"than the limit of {max_bytes:,}"
        )


def open_netcdf(path: Path, size: int, max_bytes: int = DEFAULT_MAX_BYTES) -> xr.Dataset:
    # xarray (and pandas under it) is imported here, not at module level, so that importing
    # app.core stays light and cannot pull in optional parallel backends it would probe.
    import xarray as xr

    with path.open("rb") as f:
        head = f.read(8)
    if head.startswith(_HDF5_SIGNATURE):
        _check_declared_sizes(path, max_bytes)
        engine = "h5netcdf"
    elif head.startswith(_NETCDF3_SIGNATURE):
        engine = "scipy"
    else:
        raise UnreadableFlowFile(
            f"{path.name!r} ({size:,} bytes) is not NetCDF: it starts with neither the HDF5 "
            "(NetCDF4) nor the classic NetCDF signature"
        )
    try:
        return xr.open_dataset(path, engine=engine, decode_timedelta=False)
    except Exception as exc:  # the backends raise many types for corrupt files
        raise _damaged(path, exc, "its variables and dimensions cannot be read") from None


def load(da: xr.DataArray, path: Path) -> np.ndarray:
    try:
        return np.asarray(da.values, dtype=np.float64)
    except Exception as exc:  # decoding a truncated or corrupt chunk fails in the backend
        raise _damaged(path, exc, f"the values of variable {da.name!r} cannot be decoded") from None


def _damaged(path: Path, exc: Exception, what: str) -> UnreadableFlowFile:
    """A refusal in the product's words; the library's own message (``OSError: … bad
    superblock version number``) goes to the log, for whoever debugs the reader."""
    log.info("flow file %r unreadable: %s: %s", path.name, type(exc).__name__, exc)
    return UnreadableFlowFile(
        f"{path.name!r} is damaged or not a NetCDF file: {what} (truncated upload? export it "
        "again as NetCDF4 or classic NetCDF)"
    )


def velocity_variables(
    ds: xr.Dataset, variables: tuple[str, str] | None
) -> tuple[xr.DataArray, xr.DataArray]:
    available = ", ".join(str(name) for name in ds.data_vars) or "none"
    if variables is not None:
        if len(variables) != 2:
            raise InvalidInput(f"variables must be a pair (u_name, v_name), got {variables!r}")
        missing = [name for name in variables if name not in ds.data_vars]
        if missing:
            raise UnreadableFlowFile(
                f"variable(s) {', '.join(missing)} not in the file; it has {available}"
            )
        return ds[variables[0]], ds[variables[1]]
    for pair in _STANDARD_NAMES:
        found = [
            [name for name, da in ds.data_vars.items() if da.attrs.get("standard_name") == sn]
            for sn in pair
        ]
        if found[0] and found[1]:
            for sn, names in zip(pair, found, strict=True):
                if len(names) > 1:
                    raise UnreadableFlowFile(
                        f"several variables have standard_name {sn}: {', '.join(names)}; "
                        "pass variables=(u_name, v_name)"
                    )
            return ds[found[0][0]], ds[found[1][0]]
    by_name = {str(name).lower(): name for name in ds.data_vars}
    for u_name, v_name in _VARIABLE_NAMES:
        if u_name in by_name and v_name in by_name:
            return ds[by_name[u_name]], ds[by_name[v_name]]
    raise UnreadableFlowFile(
        "no current variables found: expected standard_name eastward_sea_water_velocity and "
        "northward_sea_water_velocity, or variables named u and v (SCHISM: depthAverageVelX/Y); "
        f"the file has {available}"
    )


def _time_dim(da: xr.DataArray) -> str | None:
    for dim in da.dims:
        coord = da.coords.get(dim)
        if coord is not None and (
            np.issubdtype(coord.dtype, np.datetime64)
            or coord.attrs.get("standard_name") == "time"
            or coord.attrs.get("axis") == "T"
        ):
            return dim
        if str(dim).lower() == "time":
            return dim
    return None


def _as_datetime64(time: datetime | np.datetime64 | str) -> np.datetime64:
    if isinstance(time, str):
        try:
            time = datetime.fromisoformat(time)
        except ValueError:
            raise InvalidInput(f"time {time!r} is not an ISO 8601 date and time") from None
    if isinstance(time, datetime) and time.tzinfo is not None:
        time = time.astimezone(UTC).replace(tzinfo=None)
    try:
        return np.datetime64(time, "ns")
    except (TypeError, ValueError):
        raise InvalidInput(f"time must be a datetime or ISO 8601 string, got {time!r}") from None


def select_time(
    da: xr.DataArray,
    time: datetime | np.datetime64 | str | None,
    time_index: int | None,
) -> xr.DataArray:
    """``da`` at one time step, with the other length-1 dimensions dropped."""
    dim = _time_dim(da)
    if time is not None and time_index is not None:
        raise InvalidInput("give time or time_index, not both")
    if dim is None:
        if time is not None or time_index is not None:
            raise InvalidInput(
                f"{da.name} has no time dimension (dimensions {da.dims}); drop time/time_index"
            )
        return da.squeeze(drop=True)
    n = da.sizes[dim]
    if time_index is not None:
        if isinstance(time_index, bool) or not isinstance(time_index, int | np.integer):
            raise InvalidInput(f"time_index must be an integer, got {time_index!r}")
        if not 0 <= time_index < n:
            raise InvalidInput(f"time_index {time_index} is out of range: the file has {n} steps")
        return da.isel({dim: int(time_index)}).squeeze(drop=True)
    if time is None:
        if n != 1:
            span = ""
            if dim in da.coords:
                span = f" from {da[dim].values[0]} to {da[dim].values[-1]}"
            raise InvalidInput(
                f"{da.name} has {n} time steps{span}; choose one with time= or time_index="
            )
        return da.isel({dim: 0}).squeeze(drop=True)
    times = da.coords.get(dim)
    if times is None or not np.issubdtype(times.dtype, np.datetime64):
        raise UnreadableFlowFile(
            f"the time coordinate of {da.name} is not decodable as dates; use time_index="
        )
    t = _as_datetime64(time)
    values = times.values.astype("datetime64[ns]")
    if not values.min() <= t <= values.max():
        raise InvalidInput(
            f"time {t} is outside the file's time range {values.min()} to {values.max()}"
        )
    nearest = int(np.argmin(np.abs(values - t)))
    return da.isel({dim: nearest}).squeeze(drop=True)


def _axis(da: xr.DataArray) -> tuple[str | None, bool | None]:
    """Which horizontal axis a coordinate variable is, and whether it is in degrees."""
    standard = str(da.attrs.get("standard_name", "")).lower()
    units = str(da.attrs.get("units", "")).lower().replace(" ", "")
    name = str(da.name).lower()
    degrees = units.startswith("degree") or None
    if standard == "longitude" or units in _GEOGRAPHIC_UNITS:
        return "x", True
    if standard == "latitude" or units in _GEOGRAPHIC_UNITS_Y:
        return "y", True
    if standard == "projection_x_coordinate":
        return "x", False
    if standard == "projection_y_coordinate":
        return "y", False
    if name in ("lon", "longitude", "nav_lon"):
        return "x", True
    if name in ("lat", "latitude", "nav_lat"):
        return "y", True
    if name in ("x", "easting") or name.endswith("node_x"):
        return "x", degrees
    if name in ("y", "northing") or name.endswith("node_y"):
        return "y", degrees
    axis = str(da.attrs.get("axis", "")).upper()
    return {"X": "x", "Y": "y"}.get(axis), degrees


def coordinates(ds: xr.Dataset, da: xr.DataArray) -> tuple[xr.DataArray, xr.DataArray, bool]:
    """The x and y coordinate variables of ``da`` and whether they are lon/lat.

    Tried in turn: 1-D axes of a raster, 2-D (curvilinear) coordinates, mesh coordinates.
    """
    dims = set(da.dims)
    if da.ndim == 2:
        groups = [
            [ds[d] for d in da.dims if d in ds.coords and ds[d].ndim == 1],
            [*(c for c in da.coords.values() if set(c.dims) == dims)]
            + [ds[n] for n in ds.data_vars if set(ds[n].dims) == dims and n != da.name],
        ]
    elif da.ndim == 1:
        groups = [_mesh_coordinates(ds, da)]
    else:
        raise UnreadableFlowFile(
            f"{da.name} has dimensions {da.dims} after choosing the time step; expected a 2-D "
            "raster or 1-D mesh nodes (give a depth-averaged or single-level field)"
        )
    for candidates in groups:
        found: dict[str, tuple[xr.DataArray, bool | None]] = {}
        for c in candidates:
            axis, degrees = _axis(c)
            if axis is not None and axis not in found:
                found[axis] = (c, degrees)
        if set(found) == {"x", "y"}:
            (x, x_deg), (y, y_deg) = found["x"], found["y"]
            return x, y, bool(x_deg or y_deg)
    raise UnreadableFlowFile(
        f"cannot find the horizontal coordinates of {da.name} (dimensions {da.dims}): "
        "expected lon/lat or x/y (projected), by standard_name, units or name"
    )


def _mesh_coordinates(ds: xr.Dataset, da: xr.DataArray) -> list[xr.DataArray]:
    """Coordinate variables of the mesh locations ``da`` is defined on (UGRID, or by dimension)."""
    mesh = ds.variables.get(str(da.attrs.get("mesh", "")))
    if mesh is not None:
        location = str(da.attrs.get("location", "node"))
        names = str(mesh.attrs.get(f"{location}_coordinates", "")).split()
        if names:
            missing = [n for n in names if n not in ds.variables]
            if missing:
                raise UnreadableFlowFile(
                    f"mesh {da.attrs['mesh']!r} names {location} coordinates "
                    f"{', '.join(missing)} that are not in the file"
                )
            return [ds[n] for n in names]
    return [ds[n] for n in ds.variables if ds[n].dims == da.dims and n != da.name]


def coordinate_crs(
    ds: xr.Dataset, da: xr.DataArray, x_da: xr.DataArray, geographic: bool, epsg: int | None
) -> CRS:
    if epsg is not None:
        return as_crs(epsg)
    if geographic:
        return LONLAT
    for holder in (da, x_da):
        ref = holder.attrs.get("grid_mapping") or holder.encoding.get("grid_mapping")
        if ref:
            name = str(ref).split(":")[0].split()[0]
            if name not in ds.variables:
                raise UnreadableFlowFile(f"grid_mapping {name!r} of {da.name} is not in the file")
            try:
                return CRS.from_cf(dict(ds[name].attrs))
            except CRSError as exc:
                raise UnreadableFlowFile(
                    f"grid_mapping {name!r} does not describe a CRS PROJ understands: {exc}"
                ) from None
    raise InvalidFlow(
        f"the coordinates of {da.name} are projected x/y but the file has no grid_mapping; "
        "pass epsg= with the CRS of the coordinates"
    )


def speed_factor(da: xr.DataArray) -> float:
    """Multiplier from the variable's units to m/s."""
    units = da.attrs.get("units")
    if units is None:
        raise InvalidFlowUnits(f"{da.name} has no units attribute; expected m/s or cm/s")
    key = " ".join(str(units).lower().split())
    for long, short in (
        ("centimeters", "cm"), ("centimetres", "cm"), ("centimeter", "cm"), ("centimetre", "cm"),
        ("meters", "m"), ("metres", "m"), ("meter", "m"), ("metre", "m"),
        ("seconds", "s"), ("second", "s"), ("sec", "s"), (" per ", "/"),
    ):  # fmt: skip
        key = key.replace(long, short)
    key = key.replace("**", "").replace("^", "").replace(".", "").replace("*", "")
    key = key.replace(" ", "")
    if key not in _SPEED_UNITS:
        raise InvalidFlowUnits(f"{da.name} has units {units!r}; expected a speed in m/s or cm/s")
    return _SPEED_UNITS[key]
