"""GeoJSON validation, projection, rasterization, signed distance, region algebra, contours.

Shapes are laid out in metres of UTM zone 10N around Walnut Grove and converted to lon/lat
where a test needs GeoJSON, so analytic answers (areas, distances, radii) are known exactly.
"""

import copy
import math

import numpy as np
import pytest
import shapely

from app.core.errors import EmptyTarget, InvalidArray, InvalidGeometry, InvalidInput
from app.core.geometry import (
    MissionGeometry,
    PathChoice,
    contour_lines,
    mask_outline,
    parse_outline,
    parse_regions,
    project,
    rasterize,
    signed_distance,
    sublevel_polygons,
)
from app.core.grid import Grid, lonlat_to_xy, xy_to_lonlat
from app.core.reach.problem import ReachProblem

EPSG = 32610
X0, Y0 = 629000.0, 4233000.0  # local origin of the test shapes (Walnut Grove, UTM 10N)


def lonlat(points_xy) -> list[list[float]]:
    """GeoJSON positions of points given in metres relative to (X0, Y0)."""
    xy = np.asarray(points_xy, dtype=float)
    lon, lat = xy_to_lonlat(xy[:, 0] + X0, xy[:, 1] + Y0, EPSG)
    return np.column_stack([lon, lat]).tolist()


def rect(x0, y0, x1, y1) -> list[tuple[float, float]]:
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]


def polygon(*rings) -> dict:
    return {"type": "Polygon", "coordinates": [lonlat(r) for r in rings]}


def feature(label, geometry, key="label") -> dict:
    return {"type": "Feature", "properties": {key: label}, "geometry": geometry}


def collection(*features) -> dict:
    return {"type": "FeatureCollection", "features": list(features)}


def local_grid(x0, y0, h, nx, ny, dy=None) -> Grid:
    """A grid whose cell centres are at X0 + x0 + i*h, Y0 + y0 + j*dy."""
    return Grid(EPSG, X0 + x0, Y0 + y0, h, h if dy is None else dy, nx, ny)


def local_xy(grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    X, Y = grid.meshgrid()
    return X - X0, Y - Y0


def shifted(geom):
    return shapely.affinity.translate(geom, X0, Y0)


# -- Parsing and validation -------------------------------------------------------------------


def test_regions_parse_with_label_or_name_in_document_order():
    regions = parse_regions(
        collection(
            feature("R2", polygon(rect(0, 0, 10, 10))),
            feature(" R1 ", polygon(rect(20, 0, 30, 10)), key="name"),
        )
    )
    assert list(regions) == ["R2", "R1"]
    assert all(isinstance(g, shapely.Polygon) for g in regions.values())
    # Still lon/lat: the first vertex is the projected origin's lon/lat.
    lon, lat = xy_to_lonlat(X0, Y0, EPSG)
    assert regions["R2"].exterior.coords[0] == pytest.approx((float(lon), float(lat)))


def test_single_feature_multipolygon_holes_and_altitude_are_accepted():
    geometry = {
        "type": "MultiPolygon",
        "coordinates": [
            [lonlat(rect(0, 0, 100, 100)), lonlat(rect(40, 40, 60, 60))],
            [[[*p, 12.5] for p in lonlat(rect(200, 0, 300, 50))]],
        ],
    }
    regions = parse_regions(feature("R3", geometry))
    projected = project(regions["R3"], EPSG)
    assert isinstance(projected, shapely.MultiPolygon)
    assert projected.area == pytest.approx(100 * 100 - 20 * 20 + 100 * 50, rel=1e-9)
    assert not projected.has_z


def test_winding_order_does_not_matter():
    ring = [(0, 0), (120, -10), (160, 90), (30, 140), (0, 0)]
    hole = [(50, 40), (90, 40), (90, 80), (50, 80), (50, 40)]
    ccw = parse_outline(polygon(ring, hole))
    cw = parse_outline(polygon(ring[::-1], hole[::-1]))
    grid = local_grid(-9.5, -19.5, 2.0, 95, 85)
    a, b = project(ccw, EPSG), project(cw, EPSG)
    assert a.area == pytest.approx(b.area, rel=1e-12)
    np.testing.assert_array_equal(rasterize(a, grid), rasterize(b, grid))
    np.testing.assert_allclose(signed_distance(a, grid), signed_distance(b, grid), atol=1e-9)


def test_outline_collection_is_merged():
    water = parse_outline(
        collection(
            feature("north", polygon(rect(0, 50, 100, 200))),
            feature("south", polygon(rect(0, 0, 100, 60))),
        )
    )
    assert isinstance(water, shapely.Polygon)
    # The union adds vertices where the edges cross, found in lon/lat: micrometres off.
    assert project(water, EPSG).area == pytest.approx(100 * 200, rel=1e-7)


def bowtie():
    return polygon([(0, 0), (100, 100), (100, 0), (0, 100), (0, 0)])


def bad_region(mutate) -> dict:
    doc = collection(
        feature("R1", polygon(rect(0, 0, 100, 100))),
        feature("R2", polygon(rect(200, 0, 300, 100))),
    )
    mutate(doc["features"][1])
    return doc


def set_ring(ring):
    def mutate(f):
        f["geometry"]["coordinates"][0] = ring

    return mutate


def set_position(k, value):
    def mutate(f):
        f["geometry"]["coordinates"][0][k] = value

    return mutate


def set_geometry(geometry):
    def mutate(f):
        f["geometry"] = geometry

    return mutate


BAD_REGIONS = {
    "bowtie": (set_geometry(bowtie()), "region 'R2' (feature 1)", "Self-intersection"),
    "empty ring": (set_ring([]), "exterior ring", "is empty"),
    "no rings": (set_geometry({"type": "Polygon", "coordinates": []}), "'R2'", "non-empty"),
    "unclosed ring": (set_ring(lonlat(rect(0, 0, 9, 9))[:-1]), "exterior ring", "not closed"),
    "too few positions": (set_ring(lonlat([(0, 0), (5, 0), (0, 0)])), "'R2'", "at least 4"),
    "collinear ring": (
        set_ring([[-121.5, 38.2], [-121.4, 38.2], [-121.3, 38.2], [-121.5, 38.2]]),
        "'R2'",
        "degenerate",
    ),
    "repeated point": (set_ring([[-121.5, 38.2]] * 5), "'R2'", "degenerate"),
    "latitude > 90": (set_position(1, [-121.5, 90.5]), "position 1", r"latitude 90.5 outside"),
    "longitude < -180": (set_position(2, [-180.5, 38.2]), "position 2", "longitude"),
    "NaN": (set_position(1, [math.nan, 38.2]), "position 1", "not finite"),
    "infinity": (set_position(2, [-121.5, math.inf]), "position 2", "not finite"),
    "string coordinates": (set_position(1, ["-121.5", "38.2"]), "'R2'", "numbers"),
    "null coordinate": (set_position(1, [-121.5, None]), "'R2'", "numbers"),
    "ragged position": (set_position(1, [-121.5]), "'R2'", "numbers"),
    "ring not a list": (set_ring("0 0, 1 1"), "exterior ring", "list"),
    "hole outside shell": (
        set_geometry(polygon(rect(0, 0, 10, 10), rect(50, 50, 60, 60))),
        "'R2'",
        "Hole lies outside shell",
    ),
    "overlapping parts": (
        set_geometry(
            {
                "type": "MultiPolygon",
                "coordinates": [[lonlat(rect(0, 0, 10, 10))], [lonlat(rect(5, 5, 15, 15))]],
            }
        ),
        "'R2'",
        "not a valid polygon",
    ),
    "empty multipolygon": (
        set_geometry({"type": "MultiPolygon", "coordinates": []}),
        "'R2'",
        "non-empty",
    ),
    "line string": (
        set_geometry({"type": "LineString", "coordinates": lonlat([(0, 0), (1, 1)])}),
        "'R2'",
        "LineString is not supported",
    ),
    "geometry collection": (
        set_geometry({"type": "GeometryCollection", "geometries": [bowtie()]}),
        "'R2'",
        "not supported",
    ),
    "unknown type": (set_geometry({"type": "Circle", "radius": 3}), "'R2'", "unknown"),
    "no geometry": (set_geometry(None), "'R2'", "has no geometry"),
    "geometry not an object": (set_geometry([1, 2]), "'R2'", "GeoJSON object"),
    "duplicate label": (
        lambda f: f["properties"].update(label="R1"),
        "region 'R1' (feature 1)",
        "already used by feature 0",
    ),
    "missing label": (lambda f: f.update(properties={}), "feature 1", "has no label"),
    "null properties": (lambda f: f.update(properties=None), "feature 1", "has no label"),
    "numeric label": (lambda f: f["properties"].update(label=7), "feature 1", "string"),
    "blank label": (lambda f: f["properties"].update(label="  "), "feature 1", "non-empty"),
    "long label": (lambda f: f["properties"].update(label="R" * 65), "feature 1", "65 char"),
    "NUL in label": (lambda f: f["properties"].update(label="R\x002"), "feature 1", "control"),
    "not a feature": (lambda f: f.update(type="Polygon"), "feature 1", "not a GeoJSON Feature"),
}


@pytest.mark.parametrize("case", list(BAD_REGIONS))
def test_bad_regions_are_rejected_naming_region_and_problem(case):
    mutate, where, problem = BAD_REGIONS[case]
    with pytest.raises(InvalidGeometry) as caught:
        parse_regions(bad_region(mutate))
    message = str(caught.value)
    assert where in message, message
    assert problem in message, message
    assert isinstance(caught.value, ValueError)


def test_huge_coordinate_lists_are_rejected_before_parsing_them():
    angle = np.linspace(0.0, 2.0 * np.pi, 200_001)
    ring = lonlat(np.column_stack([100.0 * np.cos(angle), 100.0 * np.sin(angle)]))
    doc = collection(feature("R1", polygon(rect(0, 0, 10, 10))), feature("R9", polygon(ring)))
    with pytest.raises(InvalidGeometry, match=r"region 'R9' \(feature 1\).*more than 100,000"):
        parse_regions(doc)
    with pytest.raises(InvalidGeometry, match=r"water outline.*more than 1,000"):
        parse_outline(polygon(ring[:2000]), max_vertices=1000)


@pytest.mark.parametrize(
    ("doc", "words"),
    [
        ([1, 2, 3], "must be a GeoJSON object"),
        ({"type": "FeatureCollection", "features": {}}, "'features' list"),
        ({"type": "Topology"}, "expected a GeoJSON FeatureCollection"),
        (polygon(rect(0, 0, 1, 1)), "bare Polygon has no label"),
        (collection(["not", "a", "feature"]), "feature 0 is not a GeoJSON Feature"),
    ],
)
def test_malformed_documents_are_rejected(doc, words):
    with pytest.raises(InvalidGeometry, match=words):
        parse_regions(doc)


def test_empty_water_and_bad_limits_are_rejected():
    with pytest.raises(InvalidGeometry, match="water outline has no polygon"):
        parse_outline(collection())
    with pytest.raises(InvalidInput, match="max_vertices"):
        parse_regions(collection(), max_vertices=0)


def test_documents_are_not_modified():
    doc = collection(feature("R1", polygon(rect(0, 0, 10, 10))))
    before = copy.deepcopy(doc)
    MissionGeometry.from_geojson(polygon(rect(0, 0, 50, 50)), doc)
    assert doc == before


# -- Rasterization and signed distance --------------------------------------------------------


def disk(cx, cy, r):
    # 4096 segments: the polygon lies within r(1 - cos(π/4096)) ≈ 3e-5 r of the circle.
    return shapely.Point(cx, cy).buffer(r, quad_segs=1024)


def test_disk_rasterizes_to_its_area():
    grid = local_grid(0.5, 0.5, 1.0, 300, 300)
    mask = rasterize(shifted(disk(150.3, 149.6, 100.0)), grid)
    # Counting centres in a disk of radius 100 cells errs by O(r^(2/3)) cells, ≪ 0.3 %.
    assert mask.sum() == pytest.approx(math.pi * 100.0**2, rel=3e-3)


def test_rectangle_rasterizes_to_the_exact_centre_count():
    grid = local_grid(0.5, 0.25, 1.0, 60, 40, dy=0.5)
    mask = rasterize(shifted(shapely.box(10.3, 5.1, 40.7, 15.9)), grid)
    xs = 0.5 + np.arange(60)
    ys = 0.25 + 0.5 * np.arange(40)
    expected = ((ys >= 5.1) & (ys <= 15.9))[:, None] & ((xs >= 10.3) & (xs <= 40.7))[None, :]
    np.testing.assert_array_equal(mask, expected)


def test_rotated_rectangle_rasterizes_to_its_area():
    grid = local_grid(0.5, 0.5, 1.0, 200, 200)
    box = shapely.affinity.rotate(shapely.box(40, 60, 160, 140), 27.0, origin="centroid")
    mask = rasterize(shifted(box), grid)
    assert mask.sum() == pytest.approx(120 * 80, rel=1e-2)


def test_disk_signed_distance_matches_analytic():
    grid = local_grid(-0.7, 0.3, 2.0, 150, 140)
    cx, cy, r = 140.0, 135.0, 60.0
    sdf = signed_distance(shifted(disk(cx, cy, r)), grid)
    x, y = local_xy(grid)
    exact = np.hypot(x - cx, y - cy) - r
    np.testing.assert_allclose(sdf, exact, rtol=0, atol=2e-3)
    assert (sdf[exact < -1e-2] < 0).all() and (sdf[exact > 1e-2] > 0).all()


def test_square_signed_distance_matches_analytic_on_anisotropic_grid():
    grid = local_grid(0.5, 0.5, 1.5, 120, 70, dy=3.0)
    lo, hi = np.array([40.2, 70.9]), np.array([120.4, 150.1])
    sdf = signed_distance(shifted(shapely.box(*lo, *hi)), grid)
    x, y = local_xy(grid)
    p = np.stack([x, y], axis=-1)
    q = np.abs(p - (lo + hi) / 2) - (hi - lo) / 2  # the classic box SDF
    exact = np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)
    np.testing.assert_allclose(sdf, exact, rtol=0, atol=1e-9)


def test_river_signed_distance_matches_brute_force_exactly():
    # A meandering reach with an island: dense (< 1 m) segments, long straight ends, concave
    # and convex banks, exercising the per-tile candidate pruning.
    t = np.linspace(0.0, 1000.0, 1500)
    west = np.column_stack([300 + 80 * np.sin(t / 90), t])
    east = np.column_stack([700 + 60 * np.sin(t / 70 + 1), t])[::-1]
    river = shapely.Polygon(np.vstack([west, east])).difference(disk(500, 500, 40))
    river = shifted(river)
    grid = local_grid(1.0, 1.0, 2.0, 500, 500)
    sdf = signed_distance(river, grid)
    X, Y = grid.meshgrid()
    rng = np.random.default_rng(3)
    k = rng.choice(grid.size, 4000, replace=False)
    points = shapely.points(X.ravel()[k], Y.ravel()[k])
    exact = shapely.distance(points, river.boundary)
    exact = np.where(shapely.intersects(river, points), -exact, exact)
    np.testing.assert_allclose(sdf.ravel()[k], exact, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(sdf <= 0, rasterize(river, grid))


def test_empty_set_is_infinitely_far():
    grid = local_grid(0.5, 0.5, 1.0, 4, 3)
    assert np.isposinf(signed_distance(shapely.MultiPolygon(), grid)).all()
    assert not rasterize(shapely.MultiPolygon(), grid).any()


# -- Mission geometry and path choices --------------------------------------------------------

# A straight reach 400 m wide and 1000 m long that forks nowhere, with labelled regions:
# R1 a strip over the west bank, R2 a band across the north end, R6 a block mid-channel,
# R7 a block on land east of the river, R8 a sliver narrower than a cell.
WATER = polygon(rect(0, 0, 400, 1000))
REGIONS = collection(
    feature("R1", polygon(rect(-50, -50, 20, 1050))),
    feature("R2", polygon(rect(0, 900, 450, 1100))),
    feature("R6", polygon(rect(100, 400, 300, 600))),
    feature("R7", polygon(rect(450, 400, 500, 600))),
    feature("R8", polygon(rect(200.2, 200.2, 200.9, 200.9))),
)


@pytest.fixture(scope="module")
def mission() -> MissionGeometry:
    return MissionGeometry.from_geojson(WATER, REGIONS)


def test_mission_is_projected_to_its_utm_zone(mission):
    assert mission.epsg == EPSG
    assert mission.water.area == pytest.approx(400_000.0, rel=1e-9)
    assert shapely.get_coordinates(mission.water).min(axis=0) == pytest.approx([X0, Y0], abs=1e-6)
    assert set(mission.regions) == {"R1", "R2", "R6", "R7", "R8"}
    with pytest.raises(TypeError):
        mission.regions["R9"] = mission.water


def test_mission_grid_pads_the_water_and_respects_the_cell_limit(mission):
    grid = mission.grid(2.0)
    xmin, ymin, xmax, ymax = grid.bounds
    assert xmin == X0 - 8.0 and ymin == Y0 - 8.0  # 4 cells of land
    assert xmax == X0 + 408.0 and ymax == Y0 + 1008.0
    assert mission.grid(5.0, padding=0.0).shape == (200, 80)
    with pytest.raises(InvalidInput, match="limit of 100,000 cells"):
        mission.grid(1.0, max_cells=100_000)


def test_path_choice_sets(mission):
    grid = mission.grid(2.0)
    targets = mission.targets(PathChoice("north", ("R1",), ("R6", "R2")), grid)
    x, y = local_xy(grid)
    shore, center = targets.shore_mask, targets.center_mask
    land = (x < 0) | (x > 400) | (y < 0) | (y > 1000)
    in_r1 = (x >= -50) & (x <= 20)
    in_r6 = (x >= 100) & (x <= 300) & (y >= 400) & (y <= 600)
    in_r2 = (y >= 900) & (y <= 1100)
    # Land and R1 are shore; the safe water is shore-free.
    assert shore[land].all() and shore[in_r1].all()
    assert not shore[~land & ~in_r1].any()
    # T_center = (R6 ∪ R2) minus T_shore: R2 loses its land and its R1 part.
    np.testing.assert_array_equal(center, (in_r6 | in_r2) & ~land & ~in_r1)
    assert not (shore & center).any()
    assert targets.center.area == pytest.approx(200 * 200 + 380 * 100, rel=1e-9)
    assert targets.safe.area == pytest.approx(380 * 1000, rel=1e-9)
    # Signed distances are exact: R6's centre is 100 m inside T_center, 180 m from T_shore
    # (the west strip ends at x = 20).
    j, i = np.unravel_index(np.argmin(np.hypot(x - 201, y - 501)), x.shape)
    assert targets.center_sdf[j, i] == pytest.approx(-99.0, abs=1e-6)
    assert targets.shore_sdf[j, i] == pytest.approx(min(201 - 20, 400 - 201), abs=1e-6)


def test_path_choices_of_a_fork_differ_as_the_paper_describes():
    # Paper §IV: two policies over the same regions, west and east lanes.
    water = polygon(rect(0, 0, 300, 600))
    regions = collection(
        feature("R1", polygon(rect(-10, -10, 310, 20))),  # downstream end
        feature("R2", polygon(rect(150, 400, 310, 610))),  # east exit
        feature("R4", polygon(rect(-10, 400, 150, 610))),  # west exit
        feature("R5", polygon(rect(140, 300, 160, 610))),  # lane divider
        feature("R3", polygon(rect(200, 500, 280, 580))),  # east target
        feature("R6", polygon(rect(20, 500, 100, 580))),  # west target
    )
    m = MissionGeometry.from_geojson(water, regions)
    grid = m.grid(4.0)
    west = m.targets(PathChoice("west", ("R1", "R2", "R5"), ("R6",)), grid)
    east = m.targets(PathChoice("east", ("R1", "R4", "R5"), ("R3",)), grid)
    x, _ = local_xy(grid)
    assert (x[west.center_mask] < 150).all() and (x[east.center_mask] > 150).all()
    assert (x[west.shore_mask & (x > 160) & (x < 300)] > 150).all()
    assert not (west.shore_mask & west.center_mask).any()


def test_targets_feed_the_solver_input_check(mission):
    grid = mission.grid(2.0)
    targets = mission.targets(PathChoice("north", ("R1",), ("R2",)), grid)
    zeros = np.zeros(grid.shape)
    problem = ReachProblem.build(
        targets.center_sdf, zeros, zeros, 1.0, grid.spacing, obstacle=targets.shore_sdf
    )
    np.testing.assert_array_equal(problem.target, targets.center_mask)


def test_centres_on_a_shared_boundary_go_to_the_shore():
    # Cell centres at x = 0, 2, 4, …: the shore strip ends exactly on the centres at x = 20,
    # where the center block starts.
    water = polygon(rect(-40, -40, 140, 140))
    regions = collection(
        feature("S", polygon(rect(-40, -40, 20, 140))),
        feature("C", polygon(rect(20, 40, 60, 80))),
    )
    m = MissionGeometry.from_geojson(water, regions)
    grid = local_grid(-50.0, -50.0, 2.0, 101, 101)
    targets = m.targets(PathChoice("edge", ("S",), ("C",)), grid)
    x, y = local_xy(grid)
    on_edge = (np.abs(x - 20) < 1e-6) & (y >= 40) & (y <= 80)
    assert on_edge.sum() == 21
    assert targets.shore_mask[on_edge].all() and not targets.center_mask[on_edge].any()
    assert targets.center_mask[(np.abs(x - 22) < 1e-6) & (y >= 40) & (y <= 80)].all()


@pytest.mark.parametrize(
    ("shore", "center", "error", "words"),
    [
        (("R1", "R9"), ("R6",), InvalidGeometry, r"'west'.*unknown region label\(s\) 'R9'"),
        ((), ("R0",), InvalidGeometry, "the mission has 'R1', 'R2'"),
        (("R1",), ("R7",), InvalidGeometry, "lie entirely on land or inside shore regions"),
        (("R1",), ("R8",), EmptyTarget, "no cell centre of the 2 × 2 m grid"),
    ],
)
def test_bad_path_choices_are_rejected(mission, shore, center, error, words):
    with pytest.raises(error, match=words):
        mission.targets(PathChoice("west", shore, center), mission.grid(2.0))


def test_shore_covering_all_water_is_rejected():
    m = MissionGeometry.from_geojson(
        polygon(rect(0, 0, 100, 100)),
        collection(feature("A", polygon(rect(-1, -1, 101, 101))), feature("B", WATER)),
    )
    with pytest.raises(InvalidGeometry, match="no safe water is left"):
        m.targets(PathChoice("p", ("A",), ("B",)), m.grid(5.0))


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("", ("R1",), ("R2",)), "non-empty name"),
        (("p", "R1", ("R2",)), "shore must be a list"),
        (("p", ("R1",), ()), "center needs at least one"),
        (("p", ("R1", "R2"), ("R2",)), "'R2' are in both shore and center"),
        (("p", (1,), ("R2",)), "must be strings"),
    ],
)
def test_path_choice_validation(args, words):
    with pytest.raises(InvalidGeometry, match=words):
        PathChoice(*args)


def test_union_and_grid_crs_mismatch(mission):
    union = mission.union(["R6", "R7"])
    assert union.area == pytest.approx(200 * 200 + 50 * 200, rel=1e-9)
    assert mission.union([]).is_empty
    other = Grid(32611, 0.0, 0.0, 1.0, 1.0, 4, 4)
    with pytest.raises(InvalidInput, match="EPSG:32611"):
        mission.targets(PathChoice("p", (), ("R6",)), other)


def test_mission_constructor_checks_projected_geometry():
    with pytest.raises(InvalidGeometry, match="water outline"):
        MissionGeometry(EPSG, shapely.LineString([(0, 0), (1, 1)]), {})
    bow = shapely.Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])
    with pytest.raises(InvalidGeometry, match=r"region 'R1'.*Self-intersection"):
        MissionGeometry(EPSG, shapely.box(0, 0, 5, 5), {"R1": bow})


# -- Contours to GeoJSON ----------------------------------------------------------------------


def to_local(positions) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    x, y = lonlat_to_xy(p[:, 0], p[:, 1], EPSG)
    return np.column_stack([x - X0, y - Y0])


@pytest.fixture(scope="module")
def radial():
    grid = local_grid(0.5, 0.5, 2.0, 150, 140)
    x, y = local_xy(grid)
    return grid, np.hypot(x - 151.3, y - 139.1)


def test_contour_of_a_radial_field_is_a_circle_of_that_radius(radial):
    grid, r = radial
    fc = contour_lines(r, grid, [50.0, 100.0, 500.0], properties={"field": "r"})
    assert [f["properties"] for f in fc["features"]] == [
        {"level": 50.0, "field": "r"},
        {"level": 100.0, "field": "r"},
        {"level": 500.0, "field": "r"},
    ]
    for feat, radius in zip(fc["features"][:2], (50.0, 100.0), strict=True):
        assert feat["geometry"]["type"] == "MultiLineString"
        (line,) = feat["geometry"]["coordinates"]
        assert line[0] == line[-1]  # closed
        xy = to_local(line)
        # Linear interpolation across a cell chords the circle by < h²/(8r) + ~1 cm rounding.
        dist = np.hypot(xy[:, 0] - 151.3, xy[:, 1] - 139.1)
        np.testing.assert_allclose(dist, radius, atol=0.03)
    assert fc["features"][2]["geometry"]["coordinates"] == []


def test_sublevel_set_of_a_radial_field_is_a_disk(radial):
    grid, r = radial
    fc = sublevel_polygons(r, grid, 100.0)
    (feat,) = fc["features"]
    assert feat["properties"] == {"level": 100.0}
    (poly,) = feat["geometry"]["coordinates"]
    (exterior,) = poly
    ring = shapely.LinearRing(to_local(exterior))
    assert ring.is_ccw  # RFC 7946: exteriors counter-clockwise
    assert shapely.Polygon(ring).area == pytest.approx(math.pi * 100.0**2, rel=1e-3)


def test_sublevel_set_of_an_annulus_has_a_clockwise_hole(radial):
    grid, r = radial
    (feat,) = sublevel_polygons(np.abs(r - 75.0), grid, 25.0)["features"]
    ((exterior, hole),) = feat["geometry"]["coordinates"]
    outer, inner = (shapely.LinearRing(to_local(ring)) for ring in (exterior, hole))
    assert outer.is_ccw and not inner.is_ccw
    area = shapely.Polygon(outer, [inner]).area
    assert area == pytest.approx(math.pi * (100.0**2 - 50.0**2), rel=2e-3)


def test_unreachable_cells_are_left_out_of_contours(radial):
    grid, r = radial
    field = np.where(r > 60.0, np.inf, r)  # e.g. MTTR with unreachable cells
    (feat,) = sublevel_polygons(field, grid, 100.0)["features"]
    (poly,) = feat["geometry"]["coordinates"]
    area = shapely.Polygon(to_local(poly[0])).area
    assert math.pi * 55.0**2 < area < math.pi * 60.0**2


def test_mask_outline_follows_cell_edges_with_cut_corners():
    grid = local_grid(0.5, 0.5, 1.0, 30, 20)
    mask = np.zeros(grid.shape, dtype=bool)
    mask[3:9, 4:14] = True  # 10 × 6 cells
    mask[12:, 20:] = True  # touches the north-east grid corner: 10 × 8 cells
    (feat,) = mask_outline(mask, grid, properties={"set": "shore"})["features"]
    assert feat["properties"] == {"set": "shore"}
    polys = [shapely.Polygon(to_local(p[0])) for p in feat["geometry"]["coordinates"]]
    areas = sorted(p.area for p in polys)
    # Each convex corner cuts a triangle of h²/8; grid-edge corners are cut too.
    # (Positions are rounded to 1e-7° ≈ 1 cm, which moves the areas by a few 0.01 m².)
    assert areas == pytest.approx(sorted([60 - 4 / 8, 80 - 4 / 8]), abs=0.05)
    corner = max(polys, key=lambda p: p.area).bounds
    assert corner[2:] == pytest.approx((30.0, 20.0), abs=0.02)  # the grid's outer edge


@pytest.mark.parametrize(
    ("call", "error", "words"),
    [
        (lambda g: contour_lines(np.zeros((3, 3)), g, 1.0), InvalidArray, "shape"),
        (lambda g: contour_lines(np.zeros(g.shape), g, math.nan), InvalidInput, "finite"),
        (lambda g: contour_lines(np.zeros(g.shape), g, "8"), InvalidInput, "number"),
        (lambda g: contour_lines(np.zeros(g.shape), g, []), InvalidInput, "no contour level"),
        (lambda g: sublevel_polygons(np.zeros(g.shape), g, [1, 2]), InvalidInput, "one level"),
        (lambda g: mask_outline(np.zeros(g.shape), g), InvalidArray, "bool"),
    ],
)
def test_contour_inputs_are_checked(call, error, words):
    with pytest.raises(error, match=words):
        call(local_grid(0.5, 0.5, 1.0, 5, 4))
