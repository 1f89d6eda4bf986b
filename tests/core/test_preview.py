"""Preview rasters: exact colours, transparency, row order, PNG round trip, map placement.

References are independent: the viridis stops as published (hex), ``colorsys`` for the hue
wheel, Pillow's decoder for the PNG, pyproj directly for the corners.
"""

import colorsys
import io
import math

import numpy as np
import pytest
from PIL import Image
from pyproj import Transformer

from app.core.errors import InvalidArray, InvalidInput
from app.core.grid import Grid
from app.core.preview import (
    VIRIDIS,
    encode_png,
    image_bounds,
    image_corners,
    render_heading,
    render_speed,
    render_time,
)

STOPS_HEX = [
    "440154",
    "472D7B",
    "3B528B",
    "2C728E",
    "21908C",
    "27AD81",
    "5DC863",
    "AADC32",
    "FDE725",
]
STOPS = [tuple(bytes.fromhex(h)) for h in STOPS_HEX]
TRANSPARENT = (0, 0, 0, 0)


def rgba_of(image, row, col):
    return tuple(int(c) for c in image[row, col])


def opaque(rgb):
    return (*rgb, 255)


# --------------------------------------------------------------------------------------------
# Time to reach


def test_time_at_the_stops_gets_the_stop_colours_exactly():
    vmax = 1800.0
    V = np.array([[vmax * k / 8 for k in range(9)]])
    image = render_time(V, vmax)
    assert image.dtype == np.uint8 and image.shape == (1, 9, 4)
    assert [rgba_of(image, 0, k) for k in range(9)] == [opaque(s) for s in STOPS]


def test_time_beyond_vmax_is_the_last_colour_and_unreachable_is_transparent():
    V = np.array([[0.0, 600.0, 601.0, 1e12, np.inf, np.nan, -5.0]])
    image = render_time(V, 600.0)
    assert rgba_of(image, 0, 0) == opaque(STOPS[0])
    assert rgba_of(image, 0, 1) == rgba_of(image, 0, 2) == rgba_of(image, 0, 3) == opaque(STOPS[-1])
    assert rgba_of(image, 0, 4) == rgba_of(image, 0, 5) == TRANSPARENT
    assert rgba_of(image, 0, 6) == opaque(STOPS[0])  # below 0 clips to the first colour


def test_time_between_stops_is_interpolated_linearly():
    vmax = 80.0  # stops every 10 s
    V = np.array([[5.0, 12.5, 77.5]])
    image = render_time(V, vmax)
    for col, (k, f) in enumerate([(0, 0.5), (1, 0.25), (7, 0.75)]):
        expected = [round(a * (1 - f) + b * f) for a, b in zip(STOPS[k], STOPS[k + 1], strict=True)]
        got = image[0, col, :3].astype(int)
        assert np.abs(got - expected).max() <= 1  # half-way values may round either way
        assert image[0, col, 3] == 255


def relative_luminance(rgb):
    """Rec. 709 relative luminance of sRGB colours given as 0–255 values."""
    c = np.asarray(rgb, dtype=float) / 255.0
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return linear @ np.array([0.2126, 0.7152, 0.0722])


def test_time_colours_grow_lighter_with_time():
    assert np.all(np.diff(relative_luminance(STOPS)) > 0.01)
    ramp = render_time(np.linspace(0.0, 1.0, 257)[None, :], 1.0)[0, :, :3]
    luminance = relative_luminance(ramp)
    # Non-decreasing up to 8-bit rounding (one step of one channel is < 5e-4 here).
    assert np.diff(luminance).min() > -5e-4
    assert luminance[-1] - luminance[0] > 0.7


def test_time_image_row_0_is_north():
    V = np.array([[0.0, 0.0], [50.0, 50.0], [100.0, np.inf]])  # row 0 south, as on a Grid
    image = render_time(V, 100.0)
    assert rgba_of(image, 2, 0) == opaque(STOPS[0])  # the southern row is the last image row
    assert rgba_of(image, 0, 0) == opaque(STOPS[-1])
    assert rgba_of(image, 0, 1) == TRANSPARENT  # north-east cell
    assert rgba_of(image, 1, 0) == opaque(STOPS[4])


def test_the_viridis_constant_is_the_published_stops():
    assert [tuple(int(c) for c in s) for s in VIRIDIS] == STOPS


# --------------------------------------------------------------------------------------------
# Heading


def test_heading_colours_of_the_cardinal_bearings():
    hx = np.array([[0.0, 1.0, 0.0, -1.0]])
    hy = np.array([[1.0, 0.0, -1.0, 0.0]])
    image = render_heading(hx, hy)
    north, east, south, west = (rgba_of(image, 0, k) for k in range(4))
    assert north == (255, 0, 0, 255)
    assert east == (128, 255, 0, 255)
    assert south == (0, 255, 255, 255)
    assert west == (128, 0, 255, 255)


def test_heading_hue_is_the_bearing_clockwise_from_north():
    bearings = np.arange(0.0, 360.0, 7.5)
    hx = 3.0 * np.sin(np.radians(bearings))[None, :]  # length does not matter
    hy = 3.0 * np.cos(np.radians(bearings))[None, :]
    image = render_heading(hx, hy)
    for k, bearing in enumerate(bearings):
        expected = [round(255 * c) for c in colorsys.hsv_to_rgb(bearing / 360.0, 1.0, 1.0)]
        assert np.abs(image[0, k, :3].astype(int) - expected).max() <= 1, bearing
        assert image[0, k, 3] == 255


def test_heading_undefined_is_transparent_and_rows_flip():
    hx = np.array([[np.nan, 0.0], [1.0, 0.0]])
    hy = np.array([[1.0, 0.0], [0.0, np.nan]])
    image = render_heading(hx, hy)
    assert rgba_of(image, 1, 0) == rgba_of(image, 1, 1) == TRANSPARENT  # southern row
    assert rgba_of(image, 0, 0) == (128, 255, 0, 255)  # north-west cell points east
    assert rgba_of(image, 0, 1) == TRANSPARENT


# --------------------------------------------------------------------------------------------
# Current speed


def test_speed_is_the_magnitude_and_land_is_transparent():
    u = np.array([[3.0, 0.0, 40.0], [0.0, 0.3, 0.0]])
    v = np.array([[4.0, 0.0, 0.0], [-10.0, -0.4, 0.0]])
    water = np.array([[True, True, False], [True, True, True]])
    image = render_speed(u, v, water, vmax=10.0)
    assert rgba_of(image, 1, 0) == opaque(STOPS[4])  # |(3, 4)| = 5 = vmax / 2
    assert rgba_of(image, 1, 1) == opaque(STOPS[0])
    assert rgba_of(image, 1, 2) == TRANSPARENT  # land, however fast
    assert rgba_of(image, 0, 0) == opaque(STOPS[-1])  # 10 m/s
    # |(0.3, -0.4)| = 0.5 m/s = vmax / 20: 0.4 of the way from stop 0 to stop 1.
    expected = [round(a * 0.6 + b * 0.4) for a, b in zip(STOPS[0], STOPS[1], strict=True)]
    assert np.abs(image[0, 1, :3].astype(int) - expected).max() <= 1


def test_speed_default_vmax_is_the_fastest_water_cell():
    u = np.array([[0.5, 1.0, 9.0]])
    v = np.zeros((1, 3))
    image = render_speed(u, v, np.array([[True, True, False]]))
    assert rgba_of(image, 0, 1) == opaque(STOPS[-1])
    assert rgba_of(image, 0, 0) == opaque(STOPS[4])
    assert rgba_of(image, 0, 2) == TRANSPARENT


def test_speed_still_or_absent_water_draws_without_error():
    zeros = np.zeros((2, 2))
    still = render_speed(zeros, zeros, np.ones((2, 2), dtype=bool))
    assert (still == np.array(opaque(STOPS[0]), dtype=np.uint8)).all()
    assert not render_speed(zeros, zeros, np.zeros((2, 2), dtype=bool)).any()


# --------------------------------------------------------------------------------------------
# Validation


@pytest.mark.parametrize("vmax", [0.0, -1.0, math.nan, math.inf, "soon", None])
def test_vmax_must_be_positive_and_finite(vmax):
    with pytest.raises(InvalidInput, match="vmax must be"):
        render_time(np.zeros((2, 2)), vmax)
    if vmax is not None:
        with pytest.raises(InvalidInput, match=r"vmax must be .*m/s"):
            render_speed(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2), dtype=bool), vmax)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: render_heading(np.zeros((2, 3)), np.zeros((3, 2))),
            r"hy has shape \(3, 2\) but hx",
        ),
        (
            lambda: render_speed(np.zeros((2, 2)), np.zeros((2, 3)), np.ones((2, 2), dtype=bool)),
            r"v has shape \(2, 3\) but u",
        ),
        (
            lambda: render_speed(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((3, 2), dtype=bool)),
            r"water has shape \(3, 2\) but u",
        ),
        (
            lambda: render_speed(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2))),
            r"water must be a boolean mask, got dtype float64",
        ),
        (lambda: render_time(np.zeros(4), 1.0), r"V must be a non-empty 2-D array"),
        (lambda: render_time(np.zeros((0, 3)), 1.0), r"V must be a non-empty 2-D array"),
        (lambda: render_time(np.zeros((2, 2, 1)), 1.0), r"V must be a non-empty 2-D array"),
        (lambda: render_time(np.zeros((2, 2), dtype=complex), 1.0), r"V must hold real numbers"),
        (lambda: render_time(np.zeros((2, 2), dtype=bool), 1.0), r"V must hold real numbers"),
        (lambda: render_heading([["a", "b"]], [[1, 2]]), r"hx must hold real numbers"),
    ],
)
def test_bad_arrays_are_named(call, message):
    with pytest.raises(InvalidArray, match=message):
        call()


# --------------------------------------------------------------------------------------------
# PNG


def test_png_decodes_to_the_same_pixels_and_is_deterministic():
    rng = np.random.default_rng(7)
    V = rng.uniform(0.0, 1200.0, size=(5, 7))
    V[rng.random((5, 7)) < 0.3] = np.inf
    image = render_time(V, 900.0)
    png = encode_png(image)
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    decoded = Image.open(io.BytesIO(png))
    assert decoded.mode == "RGBA" and decoded.size == (7, 5)  # (width, height)
    np.testing.assert_array_equal(np.asarray(decoded), image)
    assert encode_png(image.copy()) == png
    assert b"tIME" not in png and b"tEXt" not in png


@pytest.mark.parametrize(
    "rgba",
    [
        np.zeros((2, 2, 4), dtype=np.float64),
        np.zeros((2, 2, 3), dtype=np.uint8),
        np.zeros((2, 2), dtype=np.uint8),
        np.zeros((0, 2, 4), dtype=np.uint8),
    ],
)
def test_png_refuses_what_is_not_rgba_bytes(rgba):
    with pytest.raises(
        InvalidArray, match=r"rgba must be a uint8 array of shape \(height, width, 4\)"
    ):
        encode_png(rgba)


# --------------------------------------------------------------------------------------------
# Placement on the map


def test_corners_are_the_outer_cell_edges_in_lonlat():
    grid = Grid(32610, 629_002.0, 4_233_003.0, 4.0, 6.0, 5, 3)
    # Outer edges: x from 629 000 to 629 020 m, y from 4 233 000 to 4 233 018 m.
    to_lonlat = Transformer.from_crs(32610, 4326, always_xy=True)
    expected = [
        to_lonlat.transform(x, y)
        for x, y in [
            (629_000, 4_233_000),
            (629_020, 4_233_000),
            (629_020, 4_233_018),
            (629_000, 4_233_018),
        ]
    ]
    corners = image_corners(grid)
    assert len(corners) == 4 and all(len(c) == 2 for c in corners)
    np.testing.assert_allclose(corners, expected, rtol=0, atol=1e-10)
    assert all(type(value) is float for corner in corners for value in corner)


def test_bounds_are_the_lonlat_box_of_the_corners_in_leaflet_order():
    # 1.2 × 1.6 km east of UTM 10N's central meridian: visibly rotated in lon/lat.
    grid = Grid(32610, 629_002.0, 4_233_002.0, 4.0, 4.0, 300, 400)
    corners = np.array(image_corners(grid))
    (south, west), (north, east) = image_bounds(grid)
    assert (south, west, north, east) == (
        corners[:, 1].min(),
        corners[:, 0].min(),
        corners[:, 1].max(),
        corners[:, 0].max(),
    )
    sw, se, ne, nw = corners
    assert sw[0] < se[0] and nw[0] < ne[0] and sw[1] < nw[1] and se[1] < ne[1]
    # Grid north turns west of true north east of the central meridian: the east edge's
    # corners sit further south than the west edge's.
    assert se[1] < sw[1] and ne[1] < nw[1]
