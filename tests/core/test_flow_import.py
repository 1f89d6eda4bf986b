"""Import of model currents (CSV, CF NetCDF raster, UGRID/SCHISM) onto the mission grid.

Fixtures are written in tmp_path from analytic fields. The reference for the rotation from
true east/north to UTM grid axes is PROJ's meridian convergence (``Proj.get_factors``), computed
independently of the importer's finite-difference Jacobian.
"""

import math

import numpy as np
import pyproj
import pytest
import xarray as xr

from app.core import errors
from app.core.flow.importers import read_csv_flow, read_netcdf_flow
from app.core.flow.regrid import regrid_points, regrid_raster
from app.core.grid import Grid

EPSG = 32610  # UTM 10N; the grid sits 1.5° east of the central meridian, γ ≈ 0.93°
LON0, LAT0 = -121.5, 38.24
_X0, _Y0 = pyproj.Transformer.from_crs(4326, EPSG, always_xy=True).transform(LON0, LAT0)
GRID = Grid(EPSG, round(_X0), round(_Y0), 50.0, 40.0, 60, 50)  # 3 km × 2 km
ROWS, COLS = np.mgrid[0 : GRID.ny, 0 : GRID.nx]
WATER = (ROWS > 10) & (ROWS < 40 - COLS // 6)  # a channel narrowing eastward
K = 2 * math.pi / 0.03  # 1/deg: wavelength 0.03° ≈ 2.6 km in lon


def east_north(lon, lat):
    """Analytic current, m/s, along true east and north."""
    return (
        0.6 + 0.3 * np.sin(K * (lon - LON0)) + 20.0 * (lat - LAT0),
        -0.2 + 0.25 * np.cos(K * (lat - LAT0)),
    )


def expected_on_grid(scale=1.0):
    """The analytic current at the water cells, rotated into grid axes by PROJ's γ."""
    X, Y = GRID.meshgrid()
    lon, lat = GRID.to_lonlat(X, Y)
    ue, vn = east_north(lon, lat)
    gamma = np.radians(pyproj.Proj(EPSG).get_factors(lon, lat).meridian_convergence)
    u = ue * np.cos(gamma) - vn * np.sin(gamma)
    v = ue * np.sin(gamma) + vn * np.cos(gamma)
    return np.where(WATER, u, 0.0) * scale, np.where(WATER, v, 0.0) * scale


def cover_lonlat(margin=0.01):
    """lon/lat bounds of the grid, widened by ``margin`` degrees."""
    X, Y = GRID.meshgrid()
    lon, lat = GRID.to_lonlat(X, Y)
    return lon.min() - margin, lon.max() + margin, lat.min() - margin, lat.max() + margin


def lonlat_axes(step=0.0008):
    w, e, s, n = cover_lonlat()
    return np.arange(w, e, step), np.arange(s, n, step)


def scattered_lonlat(n=4000, seed=1):
    w, e, s, n_ = cover_lonlat()
    rng = np.random.default_rng(seed)
    lon = np.concatenate([rng.uniform(w, e, n), [w, e, w, e]])
    lat = np.concatenate([rng.uniform(s, n_, n), [s, s, n_, n_]])
    return lon, lat


def write_csv(path, header, rows):
    lines = [",".join(header)] + [",".join(str(c) for c in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def raster_dataset(times=None, units="m/s", scale=1.0):
    lon, lat = lonlat_axes()
    LON, LAT = np.meshgrid(lon, lat)
    ue, vn = east_north(LON, LAT)
    coords = {
        "lat": ("lat", lat, {"standard_name": "latitude", "units": "degrees_north"}),
        "lon": ("lon", lon, {"standard_name": "longitude", "units": "degrees_east"}),
    }
    dims = ("lat", "lon")
    if times is not None:
        coords["time"] = ("time", times)
        dims = ("time", *dims)
        factors = np.arange(1, len(times) + 1, dtype=float)[:, None, None]
        ue, vn = ue[None] * factors, vn[None] * factors
    attrs_u = {"standard_name": "eastward_sea_water_velocity", "units": units}
    attrs_v = {"standard_name": "northward_sea_water_velocity", "units": units}
    return xr.Dataset(
        {"uo": (dims, ue * scale, attrs_u), "vo": (dims, vn * scale, attrs_v)}, coords=coords
    )


def close(u, v, expected, atol):
    eu, ev = expected
    assert np.abs(u - eu).max() < atol and np.abs(v - ev).max() < atol
    assert not np.any(u[~WATER]) and not np.any(v[~WATER])


# ---------------------------------------------------------------- CSV


def test_csv_lonlat_points_are_interpolated_and_rotated(tmp_path):
    lon, lat = scattered_lonlat()
    ue, vn = east_north(lon, lat)
    path = write_csv(
        tmp_path / "f.csv", ["lon", "lat", "u", "v"], zip(lon, lat, ue, vn, strict=True)
    )
    u, v = read_csv_flow(path, GRID, WATER)
    close(u, v, expected_on_grid(), atol=0.02)
    # The rotation matters: east/north taken as grid axes would be off by γ·|w| ≈ 0.01 m/s.
    _, ev = expected_on_grid()
    _, unrotated = east_north(*GRID.to_lonlat(*GRID.meshgrid()))
    assert np.abs(v - ev)[WATER].mean() < 0.1 * np.abs(unrotated - ev)[WATER].mean()


def test_csv_xy_in_grid_crs_is_exact_for_a_linear_field(tmp_path):
    rng = np.random.default_rng(2)
    xmin, ymin, xmax, ymax = GRID.bounds
    x = np.concatenate([rng.uniform(xmin, xmax, 500), [xmin, xmax, xmin, xmax]])
    y = np.concatenate([rng.uniform(ymin, ymax, 500), [ymin, ymin, ymax, ymax]])
    fu = 0.1 + 1e-4 * (x - xmin) - 2e-4 * (y - ymin)
    fv = -0.3 + 5e-5 * (x - xmin)
    rows = zip(fv, fu, x, y, ["a"] * len(x), strict=True)
    path = write_csv(tmp_path / "f.csv", [" V", "U ", "X", "y", "name"], rows)
    u, v = read_csv_flow(path, GRID, WATER)
    X, Y = GRID.meshgrid()
    exact_u = 0.1 + 1e-4 * (X - xmin) - 2e-4 * (Y - ymin)
    exact_v = -0.3 + 5e-5 * (X - xmin)
    np.testing.assert_allclose(u[WATER], exact_u[WATER], atol=1e-9)
    np.testing.assert_allclose(v[WATER], exact_v[WATER], atol=1e-9)


def test_csv_xy_in_another_crs_is_rotated_between_the_zones(tmp_path):
    """A uniform current along UTM 11N axes, seen on the UTM 10N grid: turned by γ10 − γ11."""
    X, Y = GRID.meshgrid()
    lon, lat = GRID.to_lonlat(X, Y)
    to11 = pyproj.Transformer.from_crs(4326, 32611, always_xy=True)
    x11, y11 = to11.transform(lon.ravel(), lat.ravel())
    pad = 200.0
    x = np.concatenate([x11, [x11.min() - pad, x11.max() + pad] * 2])
    y = np.concatenate([y11, [y11.min() - pad] * 2 + [y11.max() + pad] * 2])
    path = write_csv(
        tmp_path / "f.csv",
        ["x", "y", "u", "v"],
        ((a, b, 1.0, 0.0) for a, b in zip(x, y, strict=True)),
    )
    u, v = read_csv_flow(path, GRID, WATER, epsg=32611)
    gamma10 = pyproj.Proj(32610).get_factors(lon, lat).meridian_convergence
    gamma11 = pyproj.Proj(32611).get_factors(lon, lat).meridian_convergence
    turn = np.radians(gamma10 - gamma11)
    np.testing.assert_allclose(np.hypot(u, v)[WATER], 1.0, rtol=1e-6)
    np.testing.assert_allclose(np.arctan2(v, u)[WATER], turn[WATER], atol=1e-5)


@pytest.mark.parametrize(
    ("content", "error", "words"),
    [
        (b"", errors.UnreadableFlowFile, "empty"),
        (b"lon,lat,u\n1,2,3\n", errors.UnreadableFlowFile, "lacks the column"),
        (b"a,b,c,d\n1,2,3,4\n", errors.UnreadableFlowFile, "lon,lat,u,v or x,y,u,v"),
        (b"lon,lat,x,y,u,v\n1,2,3,4,5,6\n", errors.UnreadableFlowFile, "both"),
        (b"lon,lon,lat,u,v\n1,2,3,4,5\n", errors.UnreadableFlowFile, "repeats"),
        (b"lon,lat,u,v\n-121.5,38.2,0.1,abc\n", errors.UnreadableFlowFile, "line 2, column v"),
        (b"lon,lat,u,v\n\n-121.5,38.2,0.1\n", errors.UnreadableFlowFile, "line 3 has 3 fields"),
        (b"lon,lat,u,v\n-121.5,38.2,nan,0\n", errors.UnreadableFlowFile, "not finite"),
        (b"lon,lat,u,v\n-121.5,38.2,0,0\n-121.4,38.2,0,0\n", errors.InvalidFlow, "span an area"),
        (
            b"x,y,u,v\n0,0,0,0\n1,1,0,0\n2,2,0,0\n3,3,0,0\n",
            errors.InvalidFlow,
            "on a line",
        ),
        (b"\xff\xfelon,lat", errors.UnreadableFlowFile, "UTF-8"),
        (b'lon,lat,u,v\n"1,2,3,4\n', errors.UnreadableFlowFile, "fields"),
        (b"lon,lat,u,v\n1\x00,2,3,4\n", errors.UnreadableFlowFile, "not a number"),
        (
            b"lon,lat,u,v\n" + b"1" * 200_000 + b",2,3,4\n",
            errors.UnreadableFlowFile,
            "not valid CSV",
        ),
    ],
)
def test_bad_csv_is_rejected_naming_the_problem(tmp_path, content, error, words):
    path = tmp_path / "bad.csv"
    path.write_bytes(content)
    with pytest.raises(error, match=words):
        read_csv_flow(path, GRID, WATER)


def test_csv_points_that_miss_part_of_the_water_say_how_much(tmp_path):
    lon, lat = scattered_lonlat()
    keep = lon < LON0 + 0.015  # the eastern part of the grid has no data
    ue, vn = east_north(lon[keep], lat[keep])
    path = write_csv(
        tmp_path / "f.csv", ["lon", "lat", "u", "v"], zip(lon[keep], lat[keep], ue, vn, strict=True)
    )
    with pytest.raises(
        errors.FlowNotCovered, match=r"\d+ of \d+ water cells \(\d+\.\d%\).*convex hull"
    ):
        read_csv_flow(path, GRID, WATER)


def test_oversized_csv_is_rejected_before_it_is_parsed(tmp_path):
    path = write_csv(tmp_path / "f.csv", ["lon", "lat", "u", "v"], [(0, 0, 0, 0)] * 300)
    with pytest.raises(errors.FlowFileTooLarge, match="limit of 1,000"):
        read_csv_flow(path, GRID, WATER, max_bytes=1000)


def test_csv_rejects_epsg_with_lonlat_and_a_missing_file(tmp_path):
    path = write_csv(tmp_path / "f.csv", ["lon", "lat", "u", "v"], [(0, 0, 0, 0)])
    with pytest.raises(errors.InvalidInput, match="epsg applies to x,y"):
        read_csv_flow(path, GRID, WATER, epsg=32610)
    with pytest.raises(errors.UnreadableFlowFile, match="cannot be read"):
        read_csv_flow(tmp_path / "nope.csv", GRID, WATER)


# ---------------------------------------------------------------- NetCDF rasters


def test_netcdf4_lonlat_raster_with_time_steps(tmp_path):
    times = np.array(["2026-05-01T00", "2026-05-01T01", "2026-05-01T02"], dtype="datetime64[ns]")
    path = tmp_path / "r.nc"
    raster_dataset(times).to_netcdf(path, engine="h5netcdf")
    u, v = read_netcdf_flow(path, GRID, WATER, time_index=0)
    close(u, v, expected_on_grid(), atol=3e-3)
    u, v = read_netcdf_flow(path, GRID, WATER, time="2026-05-01T03:10:00+02:00")
    close(u, v, expected_on_grid(2.0), atol=6e-3)
    u, v = read_netcdf_flow(path, GRID, WATER, time=np.datetime64("2026-05-01T02:00"))
    close(u, v, expected_on_grid(3.0), atol=9e-3)


def test_netcdf3_raster_in_cm_per_s_descending_latitude(tmp_path):
    ds = raster_dataset(units="cm s-1", scale=100.0).isel(lat=slice(None, None, -1))
    path = tmp_path / "r3.nc"
    ds.to_netcdf(path, engine="scipy", format="NETCDF3_64BIT")
    assert path.read_bytes()[:3] == b"CDF"
    u, v = read_netcdf_flow(path, GRID, WATER)
    close(u, v, expected_on_grid(), atol=3e-3)


def test_netcdf_lon_0_360_and_x_before_y(tmp_path):
    ds = raster_dataset()
    ds = ds.assign_coords(lon=ds.lon % 360).transpose("lon", "lat")
    path = tmp_path / "r.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    u, v = read_netcdf_flow(path, GRID, WATER)
    close(u, v, expected_on_grid(), atol=3e-3)


def test_netcdf_projected_raster_with_grid_mapping(tmp_path):
    """x/y in UTM 10N with a CF transverse_mercator mapping: no rotation, exact for linear."""
    xmin, ymin, xmax, ymax = GRID.bounds
    xs, ys = np.arange(xmin - 100, xmax + 100, 70.0), np.arange(ymin - 100, ymax + 100, 70.0)
    XS, YS = np.meshgrid(xs, ys)
    mapping = pyproj.CRS.from_epsg(EPSG).to_cf()
    ds = xr.Dataset(
        {
            "u": (("y", "x"), 0.2 + 1e-4 * (XS - xmin), {"units": "m/s", "grid_mapping": "crs"}),
            "v": (("y", "x"), 0.1 - 5e-5 * (YS - ymin), {"units": "m/s", "grid_mapping": "crs"}),
            "crs": ((), 0, mapping),
        },
        coords={
            "x": ("x", xs, {"standard_name": "projection_x_coordinate", "units": "m"}),
            "y": ("y", ys, {"standard_name": "projection_y_coordinate", "units": "m"}),
        },
    )
    path = tmp_path / "p.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    u, v = read_netcdf_flow(path, GRID, WATER)
    X, Y = GRID.meshgrid()
    np.testing.assert_allclose(u[WATER], (0.2 + 1e-4 * (X - xmin))[WATER], atol=1e-6)
    np.testing.assert_allclose(v[WATER], (0.1 - 5e-5 * (Y - ymin))[WATER], atol=1e-6)
    del ds["crs"], ds["u"].attrs["grid_mapping"], ds["v"].attrs["grid_mapping"]
    bare = tmp_path / "bare.nc"
    ds.to_netcdf(bare, engine="h5netcdf")
    with pytest.raises(errors.InvalidFlow, match="no grid_mapping; pass epsg"):
        read_netcdf_flow(bare, GRID, WATER)
    u2, _ = read_netcdf_flow(bare, GRID, WATER, epsg=EPSG)
    np.testing.assert_allclose(u2, u, atol=1e-12)


def test_netcdf_curvilinear_lonlat_is_treated_as_points(tmp_path):
    lon, lat = lonlat_axes(0.001)
    LON, LAT = np.meshgrid(lon, lat)
    LON = LON + 0.002 * np.sin(LAT * 300)  # a skewed, non-rectilinear mesh
    ue, vn = east_north(LON, LAT)
    ds = xr.Dataset(
        {
            "u": (("j", "i"), ue, {"units": "m/s", "coordinates": "nav_lat nav_lon"}),
            "v": (("j", "i"), vn, {"units": "m/s", "coordinates": "nav_lat nav_lon"}),
            "nav_lon": (("j", "i"), LON, {"units": "degrees_east"}),
            "nav_lat": (("j", "i"), LAT, {"units": "degrees_north"}),
        }
    )
    path = tmp_path / "c.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    u, v = read_netcdf_flow(path, GRID, WATER)
    close(u, v, expected_on_grid(), atol=1e-2)


# ---------------------------------------------------------------- unstructured


def test_ugrid_node_file(tmp_path):
    lon, lat = scattered_lonlat(3000, seed=3)
    ue, vn = east_north(lon, lat)
    times = np.array(["2026-05-01T00", "2026-05-01T06"], dtype="datetime64[ns]")
    ds = xr.Dataset(
        {
            "mesh2d": ((), 0, {"cf_role": "mesh_topology", "node_coordinates": "mesh2d_node_x mesh2d_node_y"}),
            "mesh2d_node_x": ("nmesh2d_node", lon, {"standard_name": "longitude", "units": "degrees_east"}),
            "mesh2d_node_y": ("nmesh2d_node", lat, {"standard_name": "latitude", "units": "degrees_north"}),
            "ucx": (("time", "nmesh2d_node"), np.stack([ue, -ue]), {
                "mesh": "mesh2d", "location": "node", "units": "m s-1",
                "standard_name": "eastward_sea_water_velocity"}),
            "ucy": (("time", "nmesh2d_node"), np.stack([vn, -vn]), {
                "mesh": "mesh2d", "location": "node", "units": "m s-1",
                "standard_name": "northward_sea_water_velocity"}),
        },
        coords={"time": ("time", times)},
    )  # fmt: skip
    path = tmp_path / "ugrid.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    u, v = read_netcdf_flow(path, GRID, WATER, time="2026-05-01T05:00")
    eu, ev = expected_on_grid()
    close(u, v, (-eu, -ev), atol=0.02)


def test_schism_style_node_file_in_utm(tmp_path):
    X, _ = GRID.meshgrid()
    rng = np.random.default_rng(4)
    xmin, ymin, xmax, ymax = GRID.bounds
    x = np.concatenate([rng.uniform(xmin, xmax, 2000), [xmin, xmax, xmin, xmax]])
    y = np.concatenate([rng.uniform(ymin, ymax, 2000), [ymin, ymin, ymax, ymax]])
    ds = xr.Dataset(
        {
            "SCHISM_hgrid_node_x": ("nSCHISM_hgrid_node", x),
            "SCHISM_hgrid_node_y": ("nSCHISM_hgrid_node", y),
            "depthAverageVelX": (("time", "nSCHISM_hgrid_node"), (1e-4 * (x - xmin))[None], {"units": "m/s"}),
            "depthAverageVelY": (("time", "nSCHISM_hgrid_node"), np.full((1, x.size), -0.4), {"units": "m/s"}),
        },
        coords={"time": ("time", np.array([3600.0]), {"units": "seconds since 2026-05-01"})},
    )  # fmt: skip
    path = tmp_path / "out2d_1.nc"
    ds.to_netcdf(path, engine="h5netcdf")
    u, v = read_netcdf_flow(path, GRID, WATER, epsg=EPSG)
    np.testing.assert_allclose(u[WATER], (1e-4 * (X - xmin))[WATER], atol=1e-9)
    np.testing.assert_allclose(v[WATER], -0.4, atol=1e-12)


# ---------------------------------------------------------------- NetCDF errors


def written(tmp_path, ds, name="bad.nc", engine="h5netcdf"):
    path = tmp_path / name
    ds.to_netcdf(path, engine=engine)
    return path


def test_not_netcdf_and_corrupt_files_are_unreadable(tmp_path):
    junk = tmp_path / "junk.nc"
    junk.write_bytes(b"<html>not a model file</html>")
    with pytest.raises(errors.UnreadableFlowFile, match="is not NetCDF"):
        read_netcdf_flow(junk, GRID, WATER)
    good = written(tmp_path, raster_dataset(), "good.nc")
    data = good.read_bytes()
    for size in (len(data) // 2, 4096, 9):
        cut = tmp_path / f"cut{size}.nc"
        cut.write_bytes(data[:size])
        with pytest.raises(errors.UnreadableFlowFile):
            read_netcdf_flow(cut, GRID, WATER)


def test_missing_variables_and_units(tmp_path):
    ds = raster_dataset().rename({"uo": "speed", "vo": "dir"})
    for var in ("speed", "dir"):
        ds[var].attrs.pop("standard_name")
    with pytest.raises(errors.UnreadableFlowFile, match=r"no current variables.*has speed, dir"):
        read_netcdf_flow(written(tmp_path, ds), GRID, WATER)
    with pytest.raises(errors.UnreadableFlowFile, match="not in the file"):
        read_netcdf_flow(written(tmp_path, ds, "b.nc"), GRID, WATER, variables=("speed", "w"))
    ds = raster_dataset()
    del ds["vo"].attrs["units"]
    with pytest.raises(errors.InvalidFlowUnits, match="vo has no units"):
        read_netcdf_flow(written(tmp_path, ds, "c.nc"), GRID, WATER)
    for units in ("knots", "mm/s", "m"):
        with pytest.raises(errors.InvalidFlowUnits, match="expected a speed in m/s or cm/s"):
            read_netcdf_flow(
                written(tmp_path, raster_dataset(units=units), f"{units[0]}.nc"), GRID, WATER
            )


@pytest.mark.parametrize("units", ["m/s", "m s-1", "m s^-1", "m.s-1", "meters per second", "m/sec"])
def test_metre_per_second_spellings_are_accepted(tmp_path, units):
    u, _ = read_netcdf_flow(written(tmp_path, raster_dataset(units=units)), GRID, WATER)
    assert np.abs(u - expected_on_grid()[0]).max() < 5e-3


def test_two_candidate_pairs_need_an_explicit_choice(tmp_path):
    ds = raster_dataset()
    ds["us"] = ds["uo"] * 2
    with pytest.raises(errors.UnreadableFlowFile, match=r"several variables .* uo, us"):
        read_netcdf_flow(written(tmp_path, ds), GRID, WATER)
    u, _ = read_netcdf_flow(written(tmp_path, ds, "b.nc"), GRID, WATER, variables=("us", "vo"))
    assert np.abs(u - 2 * expected_on_grid()[0]).max() < 1e-2


def test_missing_values_in_water_are_an_error_not_a_zero(tmp_path):
    ds = raster_dataset()
    ds["uo"][20:25, 30:35] = np.nan  # a hole in the model's field over the channel
    with pytest.raises(errors.FlowNotCovered, match=r"get no value: .*missing values"):
        read_netcdf_flow(written(tmp_path, ds), GRID, WATER)
    ds = raster_dataset()
    ds["vo"][20:25, 30:35] = -999.0  # an undeclared fill value
    with pytest.raises(errors.InvalidFlow, match="faster than 15 m/s"):
        read_netcdf_flow(written(tmp_path, ds, "b.nc"), GRID, WATER)


def test_raster_smaller_than_the_mission_is_reported(tmp_path):
    ds = raster_dataset().isel(lon=slice(0, 20))
    with pytest.raises(errors.FlowNotCovered, match="outside the extent of the raster"):
        read_netcdf_flow(written(tmp_path, ds), GRID, WATER)


def test_time_selection_errors(tmp_path):
    times = np.array(["2026-05-01T00", "2026-05-01T01"], dtype="datetime64[ns]")
    path = written(tmp_path, raster_dataset(times))
    with pytest.raises(errors.InvalidInput, match="2 time steps from 2026-05-01T00"):
        read_netcdf_flow(path, GRID, WATER)
    with pytest.raises(errors.InvalidInput, match="outside the file's time range"):
        read_netcdf_flow(path, GRID, WATER, time="2026-05-02T00:00")
    with pytest.raises(errors.InvalidInput, match="not both"):
        read_netcdf_flow(path, GRID, WATER, time="2026-05-01T00:00", time_index=0)
    with pytest.raises(errors.InvalidInput, match="out of range"):
        read_netcdf_flow(path, GRID, WATER, time_index=2)
    with pytest.raises(errors.InvalidInput, match="ISO 8601"):
        read_netcdf_flow(path, GRID, WATER, time="yesterday")
    static = written(tmp_path, raster_dataset(), "static.nc")
    with pytest.raises(errors.InvalidInput, match="no time dimension"):
        read_netcdf_flow(static, GRID, WATER, time_index=0)


def test_depth_levels_must_be_reduced_first(tmp_path):
    ds = raster_dataset().expand_dims(depth=[0.5, 2.0, 5.0])
    with pytest.raises(errors.UnreadableFlowFile, match="depth-averaged or single-level"):
        read_netcdf_flow(written(tmp_path, ds), GRID, WATER)


def test_oversized_netcdf_file_and_decoded_arrays(tmp_path):
    path = written(tmp_path, raster_dataset())
    with pytest.raises(errors.FlowFileTooLarge, match="bytes, more than the limit"):
        read_netcdf_flow(path, GRID, WATER, max_bytes=path.stat().st_size - 1)
    lon, lat = np.linspace(-122, -121, 1000), np.linspace(38, 39, 1000)
    bomb = xr.Dataset(
        {
            "u": (("lat", "lon"), np.zeros((1000, 1000)), {"units": "m/s"}),
            "v": (("lat", "lon"), np.zeros((1000, 1000)), {"units": "m/s"}),
        },
        coords={"lon": lon, "lat": lat},
    )
    packed = tmp_path / "bomb.nc"
    bomb.to_netcdf(packed, engine="h5netcdf", encoding={k: {"zlib": True} for k in ("u", "v")})
    assert packed.stat().st_size < 1_000_000
    # Refused from the declared shapes, before anything is decompressed.
    with pytest.raises(errors.FlowFileTooLarge, match=r"'u' .* decompresses to 8,000,000 bytes"):
        read_netcdf_flow(packed, GRID, WATER, max_bytes=1_000_000)
    # Each variable fits but the chosen u and v together do not: refused before reading them.
    with pytest.raises(errors.FlowFileTooLarge, match="decode to 16,000,000 bytes"):
        read_netcdf_flow(packed, GRID, WATER, max_bytes=10_000_000)


# ---------------------------------------------------------------- regrid checks


def test_regrid_rejects_a_mask_of_the_wrong_shape_and_bad_axes():
    with pytest.raises(errors.InvalidArray, match="grid's shape"):
        regrid_points(GRID, WATER[:-1], [0, 1, 0], [0, 0, 1], [0] * 3, [0] * 3, crs=EPSG)
    with pytest.raises(errors.InvalidArray, match="no water"):
        regrid_points(GRID, np.zeros_like(WATER), [0, 1, 0], [0, 0, 1], [0] * 3, [0] * 3, crs=EPSG)
    with pytest.raises(errors.InvalidFlow, match="not strictly"):
        regrid_raster(GRID, WATER, [0, 2, 1], [0, 1], np.zeros((2, 3)), np.zeros((2, 3)), crs=EPSG)
    with pytest.raises(errors.InvalidArray, match="do not match"):
        regrid_raster(GRID, WATER, [0, 1, 2], [0, 1], np.zeros((3, 2)), np.zeros((3, 2)), crs=EPSG)
    with pytest.raises(errors.InvalidInput, match="PROJ knows"):
        regrid_points(GRID, WATER, [0, 1, 0], [0, 0, 1], [0] * 3, [0] * 3, crs="EPSG:0")
    lon, lat = scattered_lonlat(50)
    with pytest.raises(errors.InvalidFlow, match=r"cannot be transformed .*95\.0"):
        regrid_points(GRID, WATER, lon, np.where(lon == lon[3], 95.0, lat), lon, lat, crs=4326)
    with pytest.raises(errors.InvalidInput, match="max_speed"):
        regrid_points(GRID, WATER, [0, 1, 0], [0, 0, 1], [0] * 3, [0] * 3, crs=EPSG, max_speed=0)
