"""Exports of a track and its drift-only velocities for flow estimation.

CSV and GeoJSON carry the velocity estimates alone; the NetCDF file is the whole trajectory in
the CF-1.6 discrete sampling geometry for a single trajectory (CF §H.4.3), with the velocity
at the fixes it was estimated around and NaN elsewhere, the form assimilation tools read.
Every export is a pure function of its input, byte for byte.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable
from datetime import UTC, datetime
from typing import Any

import numpy as np

from app.core.errors import InvalidInput
from app.core.fixes import MODES, Fix
from app.core.track.order import canonical_fixes, epoch_us
from app.core.track.velocity import DriftVelocities, drift_velocities

__all__ = [
    "CSV_COLUMNS",
    "MAX_DRIFTER_ID",
    "trajectory_netcdf",
    "velocities_csv",
    "velocities_geojson",
]

CSV_COLUMNS = ("time", "lat", "lon", "u", "v", "u_true", "v_true", "segment", "fix_index")
"""Header of :func:`velocities_csv`: ISO 8601 UTC time, degrees, m/s (grid axes, then true
east/north), drift run number and middle-fix index."""

MAX_DRIFTER_ID = 64
"""Longest drifter identifier, in characters, written into a trajectory file."""

_TIME_UNITS = "seconds since 1970-01-01T00:00:00Z"
_METHOD = (
    "Drift-only velocity: positions in a local UTM zone smoothed by a 2-element moving "
    "average, finite differences of consecutive smoothed positions, only where the fix and "
    "both its neighbours report drift and no interval exceeds the gap limit; stored at the "
    "middle fix of the three used (with irregular sampling the estimate's own time differs "
    "from that fix's by at most a quarter of the longer interval); NaN where none exists."
)


def velocities_csv(velocities: DriftVelocities) -> str:
    """The estimates as CSV text: a header of :data:`CSV_COLUMNS`, then one row each.

    Floats are written in their shortest round-trip form, times as
    ``YYYY-MM-DDTHH:MM:SS.ffffff+00:00``; lines end with ``\\n``.
    """
    _check_velocities(velocities)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in _rows(velocities):
        writer.writerow([row["time"], *(repr(row[c]) for c in CSV_COLUMNS[1:])])
    return out.getvalue()


def velocities_geojson(velocities: DriftVelocities) -> dict[str, Any]:
    """The estimates as a GeoJSON FeatureCollection (RFC 7946) of Point features.

    Each feature's ``properties`` hold ``time`` (ISO 8601 UTC), ``u``, ``v`` (m/s, UTM grid
    axes), ``u_true``, ``v_true`` (m/s, true east/north), ``segment`` and ``fix_index``; the
    collection's ``utm_epsg`` member names the zone of the grid axes. Only JSON types are used
    (no NaN), so ``json.dumps(..., allow_nan=False)`` accepts it.
    """
    _check_velocities(velocities)
    features = []
    for row in _rows(velocities):
        lon, lat = row.pop("lon"), row.pop("lat")
        features.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [lon, lat]},
                "properties": row,
            }
        )
    return {"type": "FeatureCollection", "utm_epsg": velocities.epsg, "features": features}


def trajectory_netcdf(
    drifter_id: str, fixes: Iterable[Fix], velocities: DriftVelocities | None = None
) -> bytes:
    """One drifter's track as a CF-1.6 trajectory NetCDF (classic format) file.

    Parameters
    ----------
    drifter_id : str
        Written to the ``trajectory`` variable (``cf_role = "trajectory_id"``); 1 to
        :data:`MAX_DRIFTER_ID` printable characters.
    fixes : iterable of Fix
        The drifter's fixes, any order, repeats allowed; one observation per
        ``canonical_fixes`` entry.
    velocities : DriftVelocities, optional
        ``drift_velocities`` of the same fixes; computed with its defaults when omitted.

    Returns
    -------
    bytes
        Dimension ``obs``; coordinates ``time`` (seconds since 1970-01-01T00:00:00Z),
        ``lat``, ``lon`` (degrees); ``eastward_sea_water_velocity`` and
        ``northward_sea_water_velocity`` (m s-1, true east/north, drift-only, NaN where none);
        ``mode`` (flags 0 drift, 1 actuate); global ``Conventions = "CF-1.6"`` and
        ``featureType = "trajectory"``.

    Raises
    ------
    InvalidInput
        No fixes, a bad drifter id, or velocities that were not estimated from these fixes.
    """
    if not isinstance(drifter_id, str) or not 0 < len(drifter_id) <= MAX_DRIFTER_ID:
        raise InvalidInput(
            f"drifter_id must be a string of 1 to {MAX_DRIFTER_ID} characters, "
            f"got {str(drifter_id)[:80]!r}"
        )
    if not drifter_id.isprintable():
        raise InvalidInput(f"drifter_id must be printable, got {drifter_id!r}")
    ordered = canonical_fixes(fixes)
    if not ordered:
        raise InvalidInput("a trajectory needs at least one fix, got none")
    if velocities is None:
        velocities = drift_velocities(ordered)
    _check_velocities(velocities)
    T = epoch_us(ordered)
    _check_belongs(velocities, T)
    n = len(ordered)
    east, north = np.full(n, np.nan), np.full(n, np.nan)
    east[velocities.fix_index] = velocities.u_true
    north[velocities.fix_index] = velocities.v_true
    mode = np.array([MODES.index(f.mode) for f in ordered], dtype=np.int8)

    def coordinate(values, attrs):
        return ("obs", values, attrs)

    def velocity(values, name, direction):
        attrs = {
            "standard_name": name,
            "long_name": f"{direction} water velocity from passive drift",
            "units": "m s-1",
        }
        return ("obs", values, attrs)

    import xarray as xr  # here, not at the top: xarray and pandas cost a process ~1 s to import

    ds = xr.Dataset(
        data_vars={
            "trajectory": ((), drifter_id, {"cf_role": "trajectory_id", "long_name": "drifter"}),
            "eastward_sea_water_velocity": velocity(east, "eastward_sea_water_velocity", "East"),
            "northward_sea_water_velocity": velocity(
                north, "northward_sea_water_velocity", "North"
            ),
            "mode": (
                "obs",
                mode,
                {
                    "long_name": "on-board controller mode",
                    "flag_values": np.arange(len(MODES), dtype=np.int8),
                    "flag_meanings": " ".join(MODES),
                },
            ),
        },
        coords={
            "time": coordinate(
                T * 1e-6,
                {
                    "standard_name": "time",
                    "long_name": "GPS fix time",
                    "units": _TIME_UNITS,
                    "calendar": "standard",
                    "axis": "T",
                },
            ),
            "lat": coordinate(
                np.array([f.lat for f in ordered]),
                {"standard_name": "latitude", "units": "degrees_north", "axis": "Y"},
            ),
            "lon": coordinate(
                np.array([f.lon for f in ordered]),
                {"standard_name": "longitude", "units": "degrees_east", "axis": "X"},
            ),
        },
        attrs={
            "Conventions": "CF-1.6",
            "featureType": "trajectory",
            "title": "Drifter GPS track with drift-only water velocity",
            "source": "driftnav telemetry",
            "comment": _METHOD,
            "time_coverage_start": _iso(ordered[0].t),
            "time_coverage_end": _iso(ordered[-1].t),
        },
    )
    ds["trajectory"].encoding["char_dim_name"] = "name_strlen"
    for name in ("time", "lat", "lon"):
        ds[name].encoding["_FillValue"] = None
    return bytes(ds.to_netcdf(engine="scipy"))


def _check_velocities(velocities: object) -> None:
    if not isinstance(velocities, DriftVelocities):
        raise InvalidInput(
            f"velocities must be DriftVelocities (from drift_velocities), got "
            f"{type(velocities).__name__}"
        )


def _check_belongs(velocities: DriftVelocities, T: np.ndarray) -> None:
    """Each estimate must lie between the neighbours of its middle fix (true by construction)."""
    centre = velocities.fix_index
    if len(centre) == 0:
        return
    if centre.min() < 1 or centre.max() > len(T) - 2:
        raise InvalidInput(
            f"velocities refer to fix {int(centre.max())} but there are {len(T)} fixes: they "
            "were not estimated from these fixes"
        )
    t = velocities.t.astype(np.int64)
    outside = (t < T[centre - 1]) | (t > T[centre + 1])
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        raise InvalidInput(
            f"velocity {k} ({velocities.t[k]}) lies outside the fixes around fix {centre[k]}: "
            "the velocities were not estimated from these fixes"
        )


def _rows(velocities: DriftVelocities) -> Iterable[dict[str, Any]]:
    for k in range(len(velocities)):
        t = velocities.t[k].astype(datetime).replace(tzinfo=UTC)
        yield {
            "time": _iso(t),
            "lat": float(velocities.lat[k]),
            "lon": float(velocities.lon[k]),
            "u": float(velocities.u[k]),
            "v": float(velocities.v[k]),
            "u_true": float(velocities.u_true[k]),
            "v_true": float(velocities.v_true[k]),
            "segment": int(velocities.segment[k]),
            "fix_index": int(velocities.fix_index[k]),
        }


def _iso(t: datetime) -> str:
    return t.astimezone(UTC).isoformat(timespec="microseconds")
