"""The oxbow scenario: a bend, a pier on its outer bank, an island and a current faster than
the motors. Geometry, current and policies on an 8 m grid (seconds); the fleet on the
scenario's own 4 m grid with the shipped solver."""

import dataclasses
import datetime as dt
import itertools
import json
import math

import numpy as np
import pytest
import shapely
from scipy import ndimage
from shapely.geometry import LineString, Point, Polygon, box, shape

from app.cli import main
from app.core.flow import TidalDischarge
from app.core.geometry import rasterize, signed_distance
from app.core.mission import Mission, own_labels
from app.core.onboard import OnboardPolicy
from app.core.planner import simulate_mission
from app.core.policy import build_policy
from app.core.reach import DEFAULT_METHOD, METHODS
from app.core.scenarios import DEMO, OXBOW, SCENARIOS, bend, get_scenario
from app.core.simulate import FleetConfig

NOW = dt.datetime(2026, 12, 12, tzinfo=dt.UTC)
FAR = 5000.0  # longer than any cut across the reach, m
FOUR = ndimage.generate_binary_structure(2, 1)


@pytest.fixture(scope="module")
def coarse():
    return Mission.from_scenario(OXBOW, resolution=8.0)


def origin(mission):
    """The centre of the bend's arc (the scenario's local origin) in mission metres."""
    x, y = mission.grid.from_lonlat(*bend.FRAME.origin)
    return float(x), float(y)


def to_local(mission, geom):
    """A geometry in mission metres as metres from the centre of the bend's arc."""
    return shapely.transform(geom, lambda c: c - origin(mission))


def to_mission(mission, geom):
    return shapely.transform(geom, lambda c: c + origin(mission))


def local(mission, label):
    return to_local(mission, mission.geometry.regions[label])


def land(mission):
    """The land of the reach, in mission metres. The published outlines are rounded to 1e-7°
    (1 cm), so the water's open ends may stop a few millimetres short of the reach's edges:
    the reach is taken 1 m in, lest such slivers join the banks across the channel."""
    return box(*mission.reach).buffer(-1.0).difference(mission.geometry.water)


def land_pieces(mission):
    """The inner bank, the outer bank and the island (local metres): the bank points of the
    flow (ψ fraction 0 and 1) tell the banks apart; the island misses the reach's edge."""
    reach = to_local(mission, box(*mission.reach).buffer(-1.0))
    land_ = to_local(mission, land(mission))
    points = {
        b["fraction"]: to_local(mission, Point(mission.grid.from_lonlat(*b["position"])))
        for b in OXBOW.flow["banks"]
    }
    pieces = {}
    for piece in land_.geoms:
        if not piece.intersects(reach.exterior):
            pieces["island"] = piece
        elif piece.contains(points[0.0]):
            pieces["inner"] = piece
        elif piece.contains(points[1.0]):
            pieces["outer"] = piece
    assert len(land_.geoms) == len(pieces) == 3
    return pieces


def cut(geom, line):
    """The pieces of ``geom`` along ``line``, in order from its start."""
    part = geom.intersection(line)
    pieces = list(getattr(part, "geoms", [part]))
    return sorted(pieces, key=lambda p: line.project(Point(p.coords[0])))


def ray(phi):
    """From the centre of the bend's arc outward at polar angle ``phi`` (degrees)."""
    return LineString(
        [(0, 0), (FAR * math.cos(math.radians(phi)), FAR * math.sin(math.radians(phi)))]
    )


def north_south(x):
    return LineString([(x, 0.0), (x, -2000.0)])


def widened(segment, by=10.0):
    """``segment`` grown by ``by`` metres at both ends: a cut across water, bank to bank."""
    (x0, y0), (x1, y1) = segment.coords[0], segment.coords[-1]
    ux, uy = (x1 - x0) / segment.length, (y1 - y0) / segment.length
    return LineString([(x0 - by * ux, y0 - by * uy), (x1 + by * ux, y1 + by * uy)])


def heading(a, b):
    return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))


def midpoint(segment):
    return segment.interpolate(0.5, normalized=True).coords[0]


def discharge(window_name):
    (phase,) = [w["phase"] for w in OXBOW.tidal_windows if w["name"] == window_name]
    return TidalDischarge(OXBOW.flow["discharge"], OXBOW.flow["tidal_amplitude"]).at_phase(phase)


def flux(mission, window, segment):
    """Discharge (m³/s) across a local segment from its walker's left to right, integrating
    the cell-centre current the solvers take (bilinear, as the simulator reads it)."""
    line = to_mission(mission, segment)
    s = np.linspace(0.0, line.length, max(2, round(line.length)) + 1)
    xy = np.array([line.interpolate(d).coords[0] for d in s])
    u = np.nan_to_num(mission.grid.interpolate(window.u, xy[:, 0], xy[:, 1]))
    v = np.nan_to_num(mission.grid.interpolate(window.v, xy[:, 0], xy[:, 1]))
    (x0, y0), (x1, y1) = line.coords[0], line.coords[-1]
    nx, ny = (y1 - y0) / line.length, -(x1 - x0) / line.length  # the walker's right
    return float(np.trapezoid(u * nx + v * ny, s)) * OXBOW.flow["depth"]


# --------------------------------------------------------------------------------------------
# Geometry


def test_registered_in_the_delta_and_projected_to_utm_10n(coarse):
    assert get_scenario("oxbow") is OXBOW is SCENARIOS["oxbow"]
    for feature in OXBOW.regions["features"]:
        geom = shape(feature["geometry"])
        assert geom.is_valid, feature["properties"]["label"]
        # The Sacramento-San Joaquin Delta, at Decker Island below Rio Vista.
        assert abs(geom.centroid.x - -121.705) < 0.02 and abs(geom.centroid.y - 38.095) < 0.02
    assert sorted(coarse.geometry.regions) == [f"R{k}" for k in range(1, 8)]
    assert coarse.grid.epsg == 32610  # chosen from the water's centroid, as for the demo
    assert sorted(OXBOW.assignments) == sorted(OXBOW.path_choices) == ["north", "south"]
    assert sum(OXBOW.assignments.values()) == 30
    assert [w["name"] for w in OXBOW.tidal_windows] == [w["name"] for w in DEMO.tidal_windows]
    assert (OXBOW.a_max, OXBOW.b_max, OXBOW.a_push) == (0.45, 0.1, 0.1)


def test_the_channel_turns_right_through_100_degrees_round_an_arc(coarse):
    water = to_local(coarse, coarse.geometry.water)
    xmin, _, _, ymax = to_local(coarse, box(*coarse.reach)).bounds

    def across(x=None, y=None):
        line = LineString([(-FAR, y), (FAR, y)]) if x is None else north_south(x)
        (piece,) = cut(water, line)
        return midpoint(piece)

    inflow = heading(across(y=ymax - 20), across(y=ymax - 320))
    outflow = heading(across(x=xmin + 200), across(x=xmin + 20))
    assert inflow == pytest.approx(-80.0, abs=1.0)  # south, 10° east
    assert outflow % 360 == pytest.approx(180.0, abs=1.0)  # west
    assert (inflow - outflow) % 360 == pytest.approx(100.0, abs=2.0)  # clockwise: a right turn
    # Round the bend (away from the pier) the channel is 150 m wide and centred on one arc of
    # three widths' radius about the local origin.
    for phi in (0.0, -20.0, -60.0, -80.0):
        (piece,) = cut(water, ray(phi))
        inner, outer = sorted(ray(phi).project(Point(c)) for c in piece.coords)
        assert outer - inner == pytest.approx(150.0, abs=2.0), phi
        assert (inner + outer) / 2 == pytest.approx(450.0, abs=2.0), phi


def test_the_pier_juts_from_the_outer_bank_at_the_apex_of_the_bend(coarse):
    pieces = land_pieces(coarse)
    pier = local(coarse, "R2")  # the pier and the shallow band round it
    assert pier.intersects(pieces["outer"]) and pier.intersects(
        to_local(coarse, coarse.geometry.water)
    )
    assert pier.distance(pieces["inner"]) > 80.0 and pier.distance(pieces["island"]) > 500.0
    # A narrow rectangle, 8 m plus the 8 m band either side, reaching 40 m (plus the band)
    # into the channel, half-way round the bend's 100° (which runs from +10° to -90°).
    corners = pier.minimum_rotated_rectangle.exterior.coords
    sides = sorted(Point(a).distance(Point(b)) for a, b in itertools.pairwise(corners))
    assert sides[0] == pytest.approx(24.0, abs=0.5)
    bank = pieces["outer"].difference(pier)  # the outer bank without the pier
    assert max(bank.distance(Point(c)) for c in pier.exterior.coords) == pytest.approx(
        48.0, abs=1.0
    )
    assert min(math.hypot(*c) for c in pier.exterior.coords) == pytest.approx(477.0, abs=1.0)
    assert math.degrees(math.atan2(pier.centroid.y, pier.centroid.x)) == pytest.approx(-40.0)
    # The outer bank: farther from the arc's centre than the channel's centreline.
    assert pieces["outer"].distance(Point(0, 0)) > 450.0 > pieces["inner"].distance(Point(0, 0))
    # To the current and the drifters the pier is land: nothing flows through it, and a
    # drifter entering it or its band has beached.
    cells = rasterize(coarse.geometry.regions["R2"], coarse.grid)
    solid = cells & ~rasterize(coarse.geometry.water, coarse.grid) & ~coarse.beyond_reach()
    assert solid.sum() >= 3
    assert coarse.hazard()[cells].all()
    for window in coarse.windows:
        assert not window.u[solid].any() and not window.v[solid].any()


def test_an_island_splits_the_channel_into_two_branches_that_rejoin(coarse):
    water = to_local(coarse, coarse.geometry.water)
    (ring,) = water.interiors
    island = Polygon(ring)
    assert island.symmetric_difference(land_pieces(coarse)["island"]).area < 1.0
    minx, miny, maxx, maxy = island.bounds
    assert maxx - minx > 350.0 and maxy - miny > 100.0
    assert local(coarse, "R1").contains(island)  # a bank for every path choice
    north, south = cut(water, north_south(island.centroid.x))
    assert north.length == pytest.approx(100.0, abs=3.0)  # the inner side of the bend
    assert south.length == pytest.approx(90.0, abs=3.0)
    for x in (maxx + 30.0, minx - 30.0):  # one channel above the head and below the tail
        assert len(cut(water, north_south(x))) == 1
    branches = {k: to_local(coarse, g) for k, g in coarse.branches.items()}
    assert branches["north"].bounds[1] > island.centroid.y > branches["south"].bounds[3]
    assert branches["north"].intersection(north).length > 0.9 * north.length
    assert branches["south"].intersection(south).length > 0.9 * south.length


def test_each_path_choice_closes_the_branch_it_does_not_take(coarse):
    water = to_local(coarse, coarse.geometry.water)
    branches = {k: to_local(coarse, g) for k, g in coarse.branches.items()}
    choices = list(coarse.path_choices.values())
    lanes, closed = own_labels(choices, "center"), own_labels(choices, "shore")
    wet = rasterize(coarse.geometry.water, coarse.grid)
    for choice in choices:
        (other,) = set(branches) - {choice.name}
        assert {"R1", "R2"} <= set(choice.shore) and "R3" in choice.center
        center = shapely.union_all([local(coarse, k) for k in choice.center])
        shore = shapely.union_all([local(coarse, k) for k in choice.shore])
        assert center.difference(water).area < 1e-6 * center.area
        assert center.intersection(shore).area < 0.02 * center.area
        # Its own lane runs down its branch and not the other; a barrier spans the other
        # branch from the island to the outer bank, and is no hazard (the other choice
        # drifts through it).
        (lane,) = lanes[choice.name]
        assert local(coarse, lane).intersects(branches[choice.name])
        assert not local(coarse, lane).intersects(branches[other])
        (barrier,) = set(closed[choice.name]) - set(lanes[other])
        band = local(coarse, barrier)
        crossing = [p for p in cut(water, north_south(band.centroid.x)) if p.intersects(band)]
        assert len(crossing) == 1 and band.buffer(1e-6).contains(crossing[0])
        assert crossing[0].distance(branches[other]) < 50.0
        open_water = rasterize(coarse.geometry.regions[barrier], coarse.grid) & wet
        open_water &= ~rasterize(coarse.geometry.regions["R1"], coarse.grid)
        assert open_water.sum() > 20 and not coarse.hazard()[open_water].any()


# --------------------------------------------------------------------------------------------
# Current


def test_the_current_outruns_the_motors_over_most_of_the_channel(coarse):
    free = rasterize(coarse.geometry.water, coarse.grid) & ~coarse.hazard()
    free &= ~coarse.beyond_reach()
    means = []
    for window in coarse.windows:
        speed = np.hypot(window.u, window.v)
        assert (speed[free] > OXBOW.a_max).mean() > 0.95, window.name
        # The mean current across the approach: discharge over depth and width.
        approach = LineString([(200.0, 400.0), (500.0, 400.0)])
        (section,) = cut(to_local(coarse, coarse.geometry.water), approach)
        q = flux(coarse, window, approach)  # flowing south: from the walker's left to right
        assert q == pytest.approx(discharge(window.name), rel=0.03)
        means.append(q / OXBOW.flow["depth"] / (section.length * math.cos(math.radians(10))))
    ebb, falling, low, rising = means  # tidal phase 0°, 90°, 180°, 270°
    assert ebb > falling > low and rising == pytest.approx(falling)
    assert 0.65 < low < ebb < 1.0
    assert low > OXBOW.a_max + 0.2


def test_the_current_follows_the_bend_and_splits_round_the_island(coarse):
    x, y = (a - b for a, b in zip(coarse.grid.meshgrid(), origin(coarse), strict=True))
    water = to_local(coarse, coarse.geometry.water)
    island = Polygon(water.interiors[0])
    free = rasterize(coarse.geometry.water, coarse.grid) & ~coarse.hazard()
    r, phi = np.hypot(x, y), np.degrees(np.arctan2(y, x))
    # Round the bend, away from the pier: within 20° of the clockwise tangent everywhere.
    bend_cells = free & (r > 380) & (r < 520) & (phi < 5) & (phi > -85) & (np.abs(phi + 40) > 8)
    assert bend_cells.sum() > 300
    for window in coarse.windows:
        q = discharge(window.name)
        t = np.radians(phi[bend_cells])
        along = window.u[bend_cells] * np.sin(t) - window.v[bend_cells] * np.cos(t)
        assert np.all(along > np.cos(np.radians(20)) * np.hypot(window.u, window.v)[bend_cells])
        # The whole discharge passes every section: none leaves through a bank.
        for angle in (0.0, -20.0, -60.0, -80.0):
            (section,) = cut(water, ray(angle))
            assert flux(coarse, window, widened(section)) == pytest.approx(q, rel=0.03), angle
        north, south = cut(water, north_south(island.centroid.x))
        # Flowing west, the walker going south has the current from left to right.
        shares = [flux(coarse, window, widened(s)) / q for s in (north, south)]
        assert sum(shares) == pytest.approx(1.0, abs=0.03)
        assert 0.35 < min(shares) and max(shares) < 0.65
        assert shares[0] > shares[1]  # the wider (north) branch takes more
        tail = LineString([(-900.0, 0.0), (-900.0, -2000.0)])
        assert flux(coarse, window, tail) == pytest.approx(q, rel=0.03)


def test_no_current_crosses_the_banks(coarse):
    wet = rasterize(coarse.geometry.water, coarse.grid)
    inside = ~coarse.beyond_reach()
    dry = ~wet & inside
    bank = wet & inside & ndimage.binary_dilation(dry, structure=FOUR)
    # The bank's normal: the gradient of the distance to the land's outline.
    distance = signed_distance(land(coarse), coarse.grid)
    gy, gx = np.gradient(distance, coarse.grid.dy, coarse.grid.dx)
    norm = np.hypot(gx, gy)
    for window in coarse.windows:
        assert not window.u[dry].any() and not window.v[dry].any()
        speed = np.hypot(window.u, window.v)
        channel = speed[wet & inside & (distance > 30.0)].mean()
        normal = np.abs(window.u * gx + window.v * gy)[bank] / norm[bank]
        # Measured: median 6 %, mean 9 % (the staircase of the rasterized bank); water
        # taken through a bank would give components of the order of the channel's speed.
        assert np.median(normal) < 0.1 * channel
        assert normal.mean() < 0.15 * channel


# --------------------------------------------------------------------------------------------
# Policies


@pytest.fixture(scope="module")
def medium():
    return Mission.from_scenario(OXBOW, resolution=6.0)


@pytest.mark.parametrize("method", METHODS)
def test_each_path_choice_aims_down_its_own_branch(medium, method):
    masks = medium.branch_masks()
    beyond = medium.beyond_reach()
    windows = medium.windows if method == "fast" else medium.windows[:1]
    for window in windows:
        for choice in medium.path_choices.values():
            (other,) = set(masks) - {choice.name}
            policy = build_policy(medium, window, choice, created=NOW, method=method)
            target = policy.target_region
            # L is only the part of the lanes clear of the danger threshold: a few cells of a
            # 90-100 m branch (D about 30 m wide at 0.15 m/s, plus the margin: one cell of
            # position and four crossed), so what shows the aim is that its own branch leads
            # to a target. At 8 m cells the margin takes the lanes wholly into D.
            own = masks[choice.name] & policy.data.safe
            assert np.isfinite(policy.data.V_center[own]).mean() > 0.9
            assert not (target & masks[other]).any()
            assert not policy.data.safe[medium.hazard() & ~beyond].any()
            # The grid ends at the reach's western (outflow) edge: its water cells flowing out
            # complete the passage, so they are targets, not a dead end.
            assert not beyond[:, 0].all()
            leaving = policy.data.safe[:, 0] & (window.u[:, 0] < 0)
            assert leaving.sum() > 5 and policy.targets.center_mask[:, 0][leaving].all()
            decoded = OnboardPolicy.decode(policy.encode())
            assert (decoded.meta.path_choice, decoded.meta.window) == (choice.name, window.name)


# --------------------------------------------------------------------------------------------
# The fleet (30 drifters, the scenario's assignments) and the command line


@pytest.fixture(scope="module")
def ebb_policies():
    mission = Mission.from_scenario(OXBOW)  # its own 4 m grid
    window = mission.windows[0]
    files = {
        name: build_policy(mission, window, choice, created=NOW, method=DEFAULT_METHOD).encode()
        for name, choice in mission.path_choices.items()
    }
    return mission, window, files


def rollout(ebb_policies, disturbance, *, controlled=True, **stress):
    mission, window, files = ebb_policies
    config = FleetConfig(
        assignments=OXBOW.assignments, launch=mission.launch, a_max=mission.a_max,
        b_max=mission.b_max, disturbance=disturbance, seed=0,
    )  # fmt: skip
    config = dataclasses.replace(config, **stress)
    return simulate_mission(mission, window, files, config, controlled=controlled).metrics()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_stress_run_passes_on_the_oxbow(ebb_policies, seed):
    """The demo's stress run (issue 12) on the oxbow, whose current outruns the motors: wind
    0.15 m/s toward the nearest bank (the design b̄ is 0.1), the true current 20 % off the
    model, GPS sigma 5 m, a fix and control every 10 s."""
    result = rollout(
        ebb_policies, "worst", seed=seed, b_max=0.15, current_error=0.2, gps_sigma=5.0,
        fix_interval=10.0,
    )  # fmt: skip
    assert result["reached_assigned"] >= 29 and result["beached"] == 0


@pytest.mark.parametrize("disturbance", ["constant", "worst"])
def test_the_controlled_fleet_takes_its_branches_without_beaching(ebb_policies, disturbance):
    result = rollout(ebb_policies, disturbance)
    assert result["drifters"] == 30
    assert result["beached"] == 0 and result["entered_shore"] == 0
    assert result["reached_assigned"] == 30
    assert result["branches"] == OXBOW.assignments


def test_the_current_alone_beaches_most_of_the_fleet(ebb_policies):
    result = rollout(ebb_policies, "constant", controlled=False)
    assert result["motors_off_fraction"] == 1.0
    assert result["beached"] > 15 and result["reached_assigned"] < 10


def test_the_cli_runs_the_oxbow(tmp_path, capsys):
    coarse = ["--scenario", "oxbow", "--resolution", "8", "--method", "fast"]
    assert main(["simulate", *coarse, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["drifters"] == 30
    per_path = result["details"]["controlled"]["per_path"]
    assert {k: v["drifters"] for k, v in per_path.items()} == OXBOW.assignments
    with pytest.raises(SystemExit, match="no path choice"):
        main(["simulate", *coarse, "--assign", "main=3"])
    with pytest.raises(SystemExit, match="--drifters goes with --side-branch"):
        main(["simulate", *coarse, "--drifters", "5"])
    assert main(["policy", "build", *coarse, "--window", "low", "--out", str(tmp_path)]) == 0
    files = sorted(p.name for p in tmp_path.glob("*.dnp"))
    assert files == ["oxbow-low-north.dnp", "oxbow-low-south.dnp"]
    capsys.readouterr()
    assert main(["policy", "inspect", str(tmp_path / "oxbow-low-south.dnp")]) == 0
    header = json.loads(capsys.readouterr().out)
    assert (header["mission"], header["path_choice"]) == ("oxbow", "south")
    assert header["grid"]["epsg"] == 32610


def test_the_cli_names_every_shipped_scenario(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    out = capsys.readouterr().out
    assert all(name in out for name in SCENARIOS)
