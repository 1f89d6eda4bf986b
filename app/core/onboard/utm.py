"""WGS84 → UTM forward projection in plain Python, for GPS fixes on board.

The drifter receives lon/lat from its GPS while the policy grid lives in a UTM zone. This is
Krüger's series for the transverse Mercator projection to third order in the third
flattening ``n`` (Karney 2011, eqs. 7–11, 35–36); the terms left out are of order
``n⁴·a ≈ 5e-5 m``, far below the < 0.1 m the controller needs, and the arithmetic is a
handful of ``sin``/``sinh`` calls that port directly to C.
"""

from __future__ import annotations

import math

from app.core.errors import InvalidInput

__all__ = ["grid_to_true_bearing", "meridian_convergence", "utm_forward", "utm_zone"]

_A = 6378137.0  # WGS84 semi-major axis, m
_F = 1 / 298.257223563  # WGS84 flattening
_K0 = 0.9996  # UTM central scale factor
_FALSE_EASTING = 500000.0
_FALSE_NORTHING_SOUTH = 10000000.0

_N = _F / (2 - _F)  # third flattening
_RECTIFYING = _A / (1 + _N) * (1 + _N**2 / 4)  # Karney eq. 14 to O(n³)
_ALPHA = (  # Karney eq. 35, to O(n³)
    _N / 2 - 2 * _N**2 / 3 + 5 * _N**3 / 16,
    13 * _N**2 / 48 - 3 * _N**3 / 5,
    61 * _N**3 / 240,
)
_E = 2 * math.sqrt(_N) / (1 + _N)  # first eccentricity


def utm_zone(epsg: int) -> tuple[int, bool]:
    """Zone number and hemisphere of a WGS84 / UTM EPSG code.

    Parameters
    ----------
    epsg : int
        32601–32660 (north) or 32701–32760 (south).

    Returns
    -------
    zone : int
        1–60.
    north : bool
        True for the northern-hemisphere variant (false northing 0).
    """
    if isinstance(epsg, int) and not isinstance(epsg, bool):
        if 32601 <= epsg <= 32660:
            return epsg - 32600, True
        if 32701 <= epsg <= 32760:
            return epsg - 32700, False
    raise InvalidInput(
        f"EPSG {epsg!r} is not a WGS84 / UTM zone; policies use EPSG 32601–32660 (north) or "
        "32701–32760 (south)"
    )


def _conformal(lon: float, lat: float, epsg: int) -> tuple[float, float, float, float, bool]:
    """``(ξ', η', t, λ, north)``: Gauss–Schreiber coordinates of the point (Karney eqs. 7–10)."""
    zone, north = utm_zone(epsg)
    if not abs(lat) < 90.0 and not math.isnan(lat):
        raise InvalidInput(f"latitude {lat!r}° is outside (−90°, 90°)")
    lam = math.radians((lon - (6 * zone - 183) + 180.0) % 360.0 - 180.0)
    sin_phi = math.sin(math.radians(lat))
    t = math.sinh(math.atanh(sin_phi) - _E * math.atanh(_E * sin_phi))
    xi = math.atan2(t, math.cos(lam))
    eta = math.atanh(math.sin(lam) / math.hypot(1.0, t))
    return xi, eta, t, lam, north


def utm_forward(lon: float, lat: float, epsg: int) -> tuple[float, float]:
    """Project a WGS84 position into the policy's UTM zone.

    Parameters
    ----------
    lon, lat : float
        Degrees (WGS84). NaN gives NaN, which the controller treats as outside the grid.
    epsg : int
        WGS84 / UTM code of the policy grid (see :func:`utm_zone`).

    Returns
    -------
    x, y : float
        Easting and northing in metres, matching PROJ to well under a millimetre within the zone.
    """
    xi, eta, _, _, north = _conformal(lon, lat, epsg)
    sx = sum(a * math.cos(2 * j * xi) * math.sinh(2 * j * eta) for j, a in enumerate(_ALPHA, 1))
    sy = sum(a * math.sin(2 * j * xi) * math.cosh(2 * j * eta) for j, a in enumerate(_ALPHA, 1))
    x = _FALSE_EASTING + _K0 * _RECTIFYING * (eta + sx)
    y = _K0 * _RECTIFYING * (xi + sy)
    return x, (y if north else y + _FALSE_NORTHING_SOUTH)


def meridian_convergence(lon: float, lat: float, epsg: int) -> float:
    """Angle from true north to grid north, degrees, positive when grid north lies east of it.

    Karney eq. 36 (the same sign convention as PROJ): positive east of the central meridian in
    the northern hemisphere.
    """
    xi, eta, t, lam, _ = _conformal(lon, lat, epsg)
    p = 1 + sum(
        2 * j * a * math.cos(2 * j * xi) * math.cosh(2 * j * eta) for j, a in enumerate(_ALPHA, 1)
    )
    q = sum(
        2 * j * a * math.sin(2 * j * xi) * math.sinh(2 * j * eta) for j, a in enumerate(_ALPHA, 1)
    )
    gamma = math.atan2(t * math.tan(lam), math.hypot(1.0, t)) + math.atan2(q, p)
    return math.degrees(gamma)


def grid_to_true_bearing(hx: float, hy: float, lon: float, lat: float, epsg: int) -> float:
    """Compass bearing (degrees clockwise from true north, in [0, 360)) of a grid heading.

    The policy's headings are unit vectors in grid (easting, northing) axes; a compass or GPS
    course is relative to true north, which differs by the meridian convergence (about 1° at
    38° N, 1.5° from the central meridian).

    Parameters
    ----------
    hx, hy : float
        Heading components along grid east and grid north.
    lon, lat : float
        Where the heading applies, degrees.
    epsg : int
        UTM code of the grid.
    """
    grid_bearing = math.degrees(math.atan2(hx, hy))
    return (grid_bearing + meridian_convergence(lon, lat, epsg)) % 360.0
