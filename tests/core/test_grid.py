"""Grid georeference, indexing, interpolation and construction, against exact references."""

import math

import numpy as np
import pytest
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info

from app.core.errors import GridTooLarge, InvalidArray, InvalidGrid, InvalidInput, InvalidSpacing
from app.core.grid import MAX_GRID_CELLS, Grid, lonlat_to_xy, utm_epsg_for, xy_to_lonlat

WALNUT_GROVE = (-121.52, 38.24)


def make_grid(**overrides) -> Grid:
    params = dict(epsg=32610, x0=629001.0, y0=4233002.0, dx=2.0, dy=4.0, nx=7, ny=5)
    params.update(overrides)
    return Grid(**params)


# -- UTM zone and projection ------------------------------------------------------------------


def test_utm_zone_of_walnut_grove_is_10n():
    assert utm_epsg_for(*WALNUT_GROVE) == 32610


@pytest.mark.parametrize(
    ("lon", "lat", "epsg"),
    [
        (151.2, -33.9, 32756),  # Sydney: southern hemisphere
        (-180.0, 10.0, 32601),
        (180.0, 10.0, 32660),  # the antimeridian belongs to zone 60
        (-121.52, 0.0, 32610),  # the equator belongs to the north
        (-121.52, -1e-9, 32710),
        (5.0, 60.0, 32631),  # regular bands, no Norway exception (as EPSG's areas of use)
    ],
)
def test_utm_zone_edge_cases(lon, lat, epsg):
    assert utm_epsg_for(lon, lat) == epsg


def test_utm_zone_matches_pyproj_areas_of_use():
    rng = np.random.default_rng(7)
    lons = rng.uniform(-179.0, 179.0, 6)
    lats = np.concatenate([rng.uniform(1.0, 83.0, 3), rng.uniform(-79.0, -1.0, 3)])
    for lon, lat in zip(lons, lats, strict=True):
        if abs((lon + 180.0) % 6.0) < 1e-6:
            continue
        found = query_utm_crs_info(
            datum_name="WGS 84", area_of_interest=AreaOfInterest(lon, lat, lon, lat)
        )
        codes = {int(info.code) for info in found}
        assert codes == {utm_epsg_for(lon, lat)}, (lon, lat)


@pytest.mark.parametrize(
    ("lon", "lat", "words"),
    [
        (-121.0, 84.5, "UTM's coverage"),
        (-121.0, -80.5, "UTM's coverage"),
        (-121.0, 91.0, "latitude"),
        (181.0, 38.0, "longitude"),
        (math.nan, 38.0, "longitude"),
        (-121.0, math.inf, "latitude"),
        ("west", 38.0, "numbers"),
    ],
)
def test_utm_zone_rejects_bad_positions(lon, lat, words):
    with pytest.raises(InvalidInput, match=words):
        utm_epsg_for(lon, lat)


def test_walnut_grove_projects_to_known_utm_coordinates():
    # Reference: PROJ, WGS 84 / UTM zone 10N.
    x, y = lonlat_to_xy(*WALNUT_GROVE, 32610)
    assert float(x) == pytest.approx(629518.831, abs=1e-3)
    assert float(y) == pytest.approx(4233479.580, abs=1e-3)


def test_lonlat_round_trip_is_exact_to_micrometres():
    grid = make_grid()
    rng = np.random.default_rng(1)
    lon = rng.uniform(-125.9, -120.1, (3, 40))
    lat = rng.uniform(30.0, 45.0, (3, 40))
    x, y = grid.from_lonlat(lon, lat)
    assert x.shape == lon.shape and y.shape == lat.shape
    lon2, lat2 = grid.to_lonlat(x, y)
    np.testing.assert_allclose(lon2, lon, rtol=0, atol=1e-10)
    np.testing.assert_allclose(lat2, lat, rtol=0, atol=1e-10)
    x2, y2 = grid.from_lonlat(lon2, lat2)
    np.testing.assert_allclose(x2, x, rtol=0, atol=1e-6)
    np.testing.assert_allclose(y2, y, rtol=0, atol=1e-6)


def test_projection_broadcasts_scalars_against_arrays():
    x, y = lonlat_to_xy(np.array([-121.52, -121.51]), 38.24, 32610)
    assert x.shape == y.shape == (2,)
    assert y[0] == pytest.approx(y[1], abs=20.0) and x[1] > x[0]


@pytest.mark.parametrize(
    ("lon", "lat", "words"),
    [(-121.0, 91.0, "outside"), (-200.0, 38.0, "outside"), (np.nan, 38.0, "not finite")],
)
def test_from_lonlat_names_the_bad_position(lon, lat, words):
    with pytest.raises(InvalidInput, match=f"position 1 .*{words}"):
        lonlat_to_xy([-121.5, lon], [38.2, lat], 32610)


def test_to_lonlat_rejects_non_finite_metres():
    with pytest.raises(InvalidInput, match="not finite"):
        xy_to_lonlat([629000.0, np.inf], [4233000.0, 4233000.0], 32610)


# -- Layout, indexing, interpolation ----------------------------------------------------------


def test_cell_centres_layout_and_bounds():
    grid = make_grid()
    assert grid.shape == (5, 7) and grid.size == 35 and grid.spacing == (2.0, 4.0)
    np.testing.assert_array_equal(grid.xs, 629001.0 + 2.0 * np.arange(7))
    np.testing.assert_array_equal(grid.ys, 4233002.0 + 4.0 * np.arange(5))
    assert grid.bounds == (629000.0, 4233000.0, 629014.0, 4233020.0)
    X, Y = grid.meshgrid()
    assert X.shape == Y.shape == grid.shape
    # a[j, i]: columns run east, rows run north, row 0 is the southern-most.
    assert X[0, 1] > X[0, 0] and X[1, 0] == X[0, 0]
    assert Y[1, 0] > Y[0, 0] and Y[0, 1] == Y[0, 0]
    assert Y[0, 0] == grid.ys.min()


def test_fractional_index_of_centres_and_edges():
    grid = make_grid()
    X, Y = grid.meshgrid()
    row, col = grid.fractional_index(X, Y)
    np.testing.assert_array_equal(row, np.arange(5)[:, None] * np.ones((1, 7)))
    np.testing.assert_array_equal(col, np.ones((5, 1)) * np.arange(7)[None, :])
    xmin, ymin, xmax, ymax = grid.bounds
    assert grid.fractional_index(xmin, ymin) == (-0.5, -0.5)
    assert grid.fractional_index(xmax, ymax) == (4.5, 6.5)


def test_interpolation_is_exact_on_bilinear_fields():
    grid = make_grid()
    X, Y = grid.meshgrid()
    xl, yl = X - grid.x0, Y - grid.y0

    def exact(xl, yl):
        return 3.0 - 0.5 * xl + 2.0 * yl + 0.25 * xl * yl

    field = exact(xl, yl)
    rng = np.random.default_rng(2)
    x = rng.uniform(grid.xs[0], grid.xs[-1], 500)
    y = rng.uniform(grid.ys[0], grid.ys[-1], 500)
    got = grid.interpolate(field, x, y)
    np.testing.assert_allclose(got, exact(x - grid.x0, y - grid.y0), rtol=1e-12, atol=1e-10)
    # At cell centres, including the outermost ones, the field is returned as is.
    np.testing.assert_allclose(grid.interpolate(field, X, Y), field, rtol=1e-12, atol=1e-12)


def test_interpolation_is_nan_beyond_outermost_centres():
    grid = make_grid()
    field = np.ones(grid.shape)
    x = np.array([grid.xs[0] - 0.01, grid.xs[-1] + 0.01, grid.xs[3], grid.xs[3]])
    y = np.array([grid.ys[2], grid.ys[2], grid.ys[0] - 0.01, grid.ys[-1] + 0.01])
    assert np.isnan(grid.interpolate(field, x, y)).all()
    assert np.isnan(grid.interpolate(field, np.nan, grid.ys[1]))


def test_interpolation_propagates_nan_only_to_neighbouring_points():
    grid = make_grid()
    field = np.zeros(grid.shape)
    field[2, 3] = np.nan
    near = grid.interpolate(field, grid.xs[3] + 0.5, grid.ys[2] + 0.5)
    far = grid.interpolate(field, grid.xs[0] + 0.5, grid.ys[0] + 0.5)
    assert np.isnan(near) and far == 0.0


@pytest.mark.parametrize("field", [np.zeros((7, 5)), np.zeros((5, 7), dtype=complex)])
def test_interpolation_rejects_wrong_fields(field):
    with pytest.raises(InvalidArray, match="field"):
        make_grid().interpolate(field, 629003.0, 4233006.0)


# -- Construction and validation --------------------------------------------------------------


def test_covering_grid_covers_padded_bounds_with_aligned_edges():
    bounds = (629003.3, 4233010.7, 629517.9, 4233985.2)
    grid = Grid.covering(bounds, 2.0, 7.5, 32610)
    xmin, ymin, xmax, ymax = grid.bounds
    assert xmin <= bounds[0] - 7.5 and ymin <= bounds[1] - 7.5
    assert xmax >= bounds[2] + 7.5 and ymax >= bounds[3] + 7.5
    # Smallest such grid: less than one cell of slack on each side.
    assert bounds[0] - 7.5 - xmin < 2.0 and xmax - (bounds[2] + 7.5) < 2.0
    assert bounds[1] - 7.5 - ymin < 2.0 and ymax - (bounds[3] + 7.5) < 2.0
    # Edges on whole multiples of the resolution.
    for edge in grid.bounds:
        assert edge / 2.0 == pytest.approx(round(edge / 2.0), abs=1e-9)


def test_covering_grids_of_overlapping_areas_share_cells():
    a = Grid.covering((1000.0, 2000.0, 1500.0, 2600.0), (2.0, 3.0), 10.0, 32610)
    b = Grid.covering((1201.0, 2101.0, 1900.0, 2900.0), (2.0, 3.0), 0.0, 32610)
    assert ((b.x0 - a.x0) / 2.0) % 1.0 == pytest.approx(0.0, abs=1e-9)
    assert ((b.y0 - a.y0) / 3.0) % 1.0 == pytest.approx(0.0, abs=1e-9)


def test_covering_a_point_gives_the_smallest_grid():
    grid = Grid.covering((629001.0, 4233001.0, 629001.0, 4233001.0), 2.0, 0.0, 32610)
    assert grid.shape == (2, 2)


def test_cell_count_guard_names_the_limit_and_a_resolution_that_fits():
    bounds = (0.0, 0.0, 1000.0, 1000.0)
    with pytest.raises(GridTooLarge, match=r"exceeds the limit of 10,000 cells") as caught:
        Grid.covering(bounds, 2.0, 0.0, 32610, max_cells=10_000)
    assert isinstance(caught.value, ValueError)
    suggested = float(str(caught.value).split("about ")[1].split(" m")[0])
    grid = Grid.covering(bounds, suggested * 1.05, 0.0, 32610, max_cells=10_000)
    assert grid.size <= 10_000


@pytest.mark.parametrize(
    ("overrides", "error", "words"),
    [
        ({"epsg": 4326}, InvalidGrid, "not projected"),
        ({"epsg": 999_999}, InvalidGrid, "EPSG:999999"),
        ({"epsg": 2227}, InvalidGrid, "not metres"),  # California zone 3, US survey feet
        ({"epsg": "32610"}, InvalidGrid, "epsg must be an integer"),
        ({"dx": 0.0}, InvalidSpacing, "dx"),
        ({"dy": math.nan}, InvalidSpacing, "dy"),
        ({"nx": 1}, InvalidGrid, "at least 2"),
        ({"ny": 2.5}, InvalidGrid, "ny must be an integer"),
        ({"nx": True}, InvalidGrid, "nx must be an integer"),
        ({"x0": math.inf}, InvalidGrid, "x0"),
        ({"y0": "north"}, InvalidGrid, "y0"),
        ({"nx": 100_000, "ny": MAX_GRID_CELLS // 10_000}, InvalidGrid, "ceiling"),
    ],
)
def test_grid_rejects_bad_parameters(overrides, error, words):
    with pytest.raises(error, match=words):
        make_grid(**overrides)


@pytest.mark.parametrize(
    ("bounds", "resolution", "padding", "max_cells", "error", "words"),
    [
        ((0.0, 0.0, 10.0), 1.0, 0.0, None, InvalidGrid, "four"),
        ((0.0, 0.0, math.nan, 10.0), 1.0, 0.0, None, InvalidGrid, "finite"),
        ((10.0, 0.0, 0.0, 10.0), 1.0, 0.0, None, InvalidGrid, "inverted"),
        ((0.0, 0.0, 10.0, 10.0), -1.0, 0.0, None, InvalidSpacing, "spacing"),
        ((0.0, 0.0, 10.0, 10.0), 1.0, -5.0, None, InvalidGrid, "padding"),
        ((0.0, 0.0, 10.0, 10.0), 1.0, 0.0, 2.5, InvalidGrid, "max_cells"),
        ((0.0, 0.0, 1e9, 1e9), 0.01, 0.0, None, InvalidGrid, "ceiling"),
    ],
)
def test_covering_rejects_bad_arguments(bounds, resolution, padding, max_cells, error, words):
    with pytest.raises(error, match=words):
        Grid.covering(bounds, resolution, padding, 32610, max_cells=max_cells)


def test_grid_values_are_normalized_and_hashable():
    grid = make_grid(nx=np.int64(7), x0=np.float32(629001.0))
    assert type(grid.nx) is int and type(grid.x0) is float
    assert grid == make_grid() and hash(grid) == hash(make_grid())
