"""Preview rasters of a policy for the planner's map: time to reach, heading and current speed.

The planner overlays these images on its Leaflet map so an operator can see what a policy does
before a fleet is launched. Every renderer returns an RGBA ``uint8`` array of shape
``(ny, nx, 4)`` whose row 0 is the NORTHERN-most row, as image files and map overlays expect;
the fields come in with the core's convention (row 0 south), so each renderer flips the rows
exactly once. Cells without a value (unreachable, no defined heading, land) are fully
transparent, ``(0, 0, 0, 0)``. :func:`image_corners` and :func:`image_bounds` place an image
on the map.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from app.core.checks import positive_finite
from app.core.errors import InvalidArray, InvalidInput
from app.core.grid import Grid

__all__ = [
    "VIRIDIS",
    "encode_png",
    "image_bounds",
    "image_corners",
    "render_heading",
    "render_speed",
    "render_time",
]

VIRIDIS = np.array(
    [
        [0x44, 0x01, 0x54],
        [0x47, 0x2D, 0x7B],
        [0x3B, 0x52, 0x8B],
        [0x2C, 0x72, 0x8E],
        [0x21, 0x90, 0x8C],
        [0x27, 0xAD, 0x81],
        [0x5D, 0xC8, 0x63],
        [0xAA, 0xDC, 0x32],
        [0xFD, 0xE7, 0x25],
    ],
    dtype=np.uint8,
)
"""Nine evenly spaced stops of viridis (sRGB), low to high: lightness increases monotonically,
so the order of values reads the same in colour, greyscale and to colour-blind viewers."""

_OPAQUE = 255


def render_time(V: np.ndarray, vmax: float) -> np.ndarray:
    """Minimum time to reach as colour: dark blue at 0 s, yellow at ``vmax`` and beyond.

    Parameters
    ----------
    V : ndarray of float, shape (ny, nx)
        Time to reach, seconds, row 0 south; ``inf`` (unreachable) and NaN are transparent.
        Values below 0 get the first colour.
    vmax : float
        Time given the last colour, seconds, finite and > 0.

    Returns
    -------
    ndarray of uint8, shape (ny, nx, 4)
        RGBA, row 0 north; colours interpolated linearly between the :data:`VIRIDIS` stops.
    """
    V = _field(V, "V")
    vmax = positive_finite(vmax, "vmax", InvalidInput, "s")
    return _colormap(V, np.isfinite(V), vmax)


def render_heading(hx: np.ndarray, hy: np.ndarray) -> np.ndarray:
    """Heading as hue: red north, yellow-green east, cyan south, violet west, round the wheel.

    The hue is the bearing, clockwise from grid north (the CRS's +y axis, which differs from
    true north by the meridian convergence, about a degree within a UTM zone), at full
    saturation and value.

    Parameters
    ----------
    hx, hy : ndarray of float, shape (ny, nx)
        East and north components of the heading, row 0 south (only the direction matters).
        Cells where either is NaN, or both are 0, have no heading and are transparent.

    Returns
    -------
    ndarray of uint8, shape (ny, nx, 4)
        RGBA, row 0 north.
    """
    hx = _field(hx, "hx")
    hy = _field(hy, "hy", like=(hx, "hx"))
    defined = np.isfinite(hx) & np.isfinite(hy) & ((hx != 0) | (hy != 0))
    bearing = np.degrees(np.arctan2(np.where(defined, hx, 0.0), np.where(defined, hy, 1.0)))
    sextant = (bearing % 360.0) / 60.0  # hue × 6
    # HSV to RGB at S = V = 1: channel n is 1 - clip(min(k, 4 - k), 0, 1), k = (n + 6 hue) mod 6.
    channels = []
    for n in (5.0, 3.0, 1.0):  # red, green, blue
        k = (n + sextant) % 6.0
        channels.append(1.0 - np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0))
    rgb = np.stack(channels, axis=-1)
    return _image(np.rint(rgb * 255.0), defined)


def render_speed(
    u: np.ndarray, v: np.ndarray, water: np.ndarray, vmax: float | None = None
) -> np.ndarray:
    """Current speed ``|w| = hypot(u, v)`` as colour over the water; land is transparent.

    Parameters
    ----------
    u, v : ndarray of float, shape (ny, nx)
        East and north current, m/s, row 0 south.
    water : ndarray of bool, shape (ny, nx)
        Cells to draw; the others (and non-finite speeds) are transparent.
    vmax : float, optional
        Speed given the last colour, m/s, finite and > 0. By default the fastest water cell
        (or 1 m/s if the water is still or absent, which then draws everything in the first
        colour).

    Returns
    -------
    ndarray of uint8, shape (ny, nx, 4)
        RGBA, row 0 north; colours as in :func:`render_time`.
    """
    u = _field(u, "u")
    v = _field(v, "v", like=(u, "u"))
    water = np.asarray(water)
    if water.dtype != bool:
        raise InvalidArray(f"water must be a boolean mask, got dtype {water.dtype}")
    _same_shape(water, "water", u, "u")
    speed = np.hypot(u, v)
    visible = water & np.isfinite(speed)
    if vmax is None:
        fastest = float(speed[visible].max()) if visible.any() else 0.0
        vmax = fastest if fastest > 0.0 else 1.0
    else:
        vmax = positive_finite(vmax, "vmax", InvalidInput, "m/s")
    return _colormap(speed, visible, vmax)


def encode_png(rgba: np.ndarray) -> bytes:
    """PNG bytes of an RGBA image; the same pixels always give the same bytes (no metadata).

    Parameters
    ----------
    rgba : ndarray of uint8, shape (height, width, 4)
        Row 0 is the top of the image, as the renderers return it.
    """
    rgba = np.asarray(rgba)
    if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4 or 0 in rgba.shape:
        raise InvalidArray(
            "rgba must be a uint8 array of shape (height, width, 4) with height, width >= 1, "
            f"got dtype {rgba.dtype} and shape {rgba.shape}"
        )
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba)).save(
        buffer, format="PNG", optimize=False, compress_level=6
    )
    return buffer.getvalue()


def image_corners(grid: Grid) -> list[list[float]]:
    """``[lon, lat]`` in degrees of the raster's corners: SW, SE, NE, NW.

    The corners are those of the grid's outer cell edges (:attr:`Grid.bounds`), so a pixel
    covers exactly its cell. Placing an image by these four points is exact up to the
    curvature of the grid lines in lon/lat, which is negligible over a mission's extent.
    """
    xmin, ymin, xmax, ymax = grid.bounds
    lon, lat = grid.to_lonlat(
        np.array([xmin, xmax, xmax, xmin]), np.array([ymin, ymin, ymax, ymax])
    )
    return [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]


def image_bounds(grid: Grid) -> list[list[float]]:
    """``[[south, west], [north, east]]`` in degrees: the lon/lat box of :func:`image_corners`.

    This is the order Leaflet's ``L.imageOverlay`` takes. A UTM raster is rotated in lon/lat
    by the meridian convergence (about 0.9° at the demo, 38.2° N and 1.5° east of its zone's
    central meridian), so an image stretched over this box has its corners misplaced by up to
    that angle times the raster's size: 20 to 26 m on the demo's 1.2 × 1.6 km raster. Place
    it by :func:`image_corners` where that matters.
    """
    lon, lat = np.array(image_corners(grid)).T
    return [[float(lat.min()), float(lon.min())], [float(lat.max()), float(lon.max())]]


def _colormap(values: np.ndarray, visible: np.ndarray, vmax: float) -> np.ndarray:
    """RGBA of ``values`` through :data:`VIRIDIS` from 0 to ``vmax``, opaque where ``visible``."""
    last = len(VIRIDIS) - 1
    position = np.clip(np.where(visible, values, 0.0) / vmax, 0.0, 1.0) * last
    below = np.minimum(np.floor(position).astype(np.intp), last - 1)
    fraction = (position - below)[..., None]
    stops = VIRIDIS.astype(np.float64)
    return _image(np.rint(stops[below] * (1.0 - fraction) + stops[below + 1] * fraction), visible)


def _image(rgb: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """RGBA uint8 of 0–255 colours (row 0 south), transparent black where not ``visible``,
    flipped so that row 0 is north."""
    rgba = np.zeros((*visible.shape, 4), dtype=np.uint8)
    rgba[visible, :3] = rgb[visible]
    rgba[visible, 3] = _OPAQUE
    return np.ascontiguousarray(rgba[::-1])


def _field(a: np.ndarray, name: str, like: tuple[np.ndarray, str] | None = None) -> np.ndarray:
    """``a`` as float64 after checking it is a non-empty 2-D real array (shaped as ``like``)."""
    a = np.asarray(a)
    if a.ndim != 2 or a.size == 0:
        raise InvalidArray(f"{name} must be a non-empty 2-D array (ny, nx), got shape {a.shape}")
    if a.dtype == bool or not (
        np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)
    ):
        raise InvalidArray(f"{name} must hold real numbers, got dtype {a.dtype}")
    if like is not None:
        _same_shape(a, name, *like)
    return a.astype(np.float64, copy=False)


def _same_shape(a: np.ndarray, name: str, ref: np.ndarray, ref_name: str) -> None:
    if a.shape != ref.shape:
        raise InvalidArray(f"{name} has shape {a.shape} but {ref_name} has shape {ref.shape}")
