"""The oxbow mission: a schematic river bend with a pier, then an island splitting the channel.

Laid out after Horseshoe Bend at Decker Island, on the Sacramento River below Rio Vista
(38.09 N, 121.71 W), but schematic: a 150 m channel arrives from the north flowing 10° east of
due south, turns right through 100° round a bend of 450 m centreline radius (three widths) and
leaves flowing west. A pier (8 × 40 m) juts from the outer bank at the
bend's apex. Past the bend an island splits the channel into a north branch (100 m, the inner
side of the bend) and a south branch (90 m); they rejoin before the reach's western edge. The
current (0.7–0.93 m/s across the channel) is stronger than the motors (ā = 0.45 m/s), so a drifter
cannot hold station or turn back: it must pick its side of the island before it gets there.
Regions, in the roles of the paper's Fig. 4:

- ``R1`` banks: land (the island included) plus a shallow band along every bank;
- ``R2`` the pier and a shallow band round it (shore for both path choices);
- ``R3`` mid-channel target down the approach and round the bend, on the inner side of the
  centreline so that it clears the pier (a target for both path choices);
- ``R4`` the north lane centre, from where the channel starts to widen down the north branch
  and on, beside ``R6``, to the reach's western end;
- ``R5`` a band across the north branch behind the island's head;
- ``R6`` the south lane centre, likewise down the south branch;
- ``R7`` a band across the south branch behind the island's head.

Path choices: *north* ``T_shore = R1 ∪ R2 ∪ R6 ∪ R7``, ``T_center = R3 ∪ R4``; *south*
``T_shore = R1 ∪ R2 ∪ R4 ∪ R5``, ``T_center = R3 ∪ R6``. The geometry is built in local
metres about the centre of the bend's arc and published in WGS84 lon/lat.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import LineString, Polygon, box
from shapely.ops import substring

from app.core.scenarios.base import BANK_BAND, LocalFrame, Scenario, tidal_windows

__all__ = ["OXBOW"]

FRAME = LocalFrame((-121.705, 38.095))  # the centre of the bend's arc

WIDTH = 150.0  # the channel above and below the island, m
RADIUS = 450.0  # centreline radius of the bend, m
TURN = 100.0  # the bend turns right (clockwise) through this angle, degrees
PHI_IN = 10.0  # polar angle about the arc's centre where the bend begins, degrees
APPROACH = 700.0  # straight approach before the bend (it runs past the reach's edge), m

# Past the bend's exit (0, -RADIUS) the river flows west; it splits at SPLIT_X and rejoins at
# JOIN_X. Each branch's centreline leaves the main line, and comes back to it, along a cosine
# taper, and so do its outer bank and the island's shore; between the tapers the branches run
# parallel to the main line. Centreline offset north of the main line and width, m.
SPLIT_X, JOIN_X, TAPER = -150.0, -750.0, 180.0
BRANCHES = {"north": (110.0, 100.0), "south": (-110.0, 90.0)}
ISLAND_ROUNDING = 10.0  # radius of the island's head and tail, m
DOMAIN = (-1000.0, -700.0, 600.0, 620.0)  # xmin, ymin, xmax, ymax of the modelled reach
ENTRY = 150.0  # where the approach crosses the reach's northern edge, m along it

PIER = (8.0, 40.0)  # width along the bank and length into the channel, m
PIER_PHI = PHI_IN - TURN / 2  # on the outer bank at the bend's apex, degrees
INNER_LINE = -15.0  # R3 runs this far left of the centreline (negative: right, inner), m
LANE_GAP = 20.0  # water between the two lanes where they run side by side, m


def _bend_line(offset: float) -> LineString:
    """The approach and the bend ``offset`` metres left of the centreline (looking
    downstream), ending at the bend's exit. The bend turns right: its left side is outer."""
    phi = np.radians(np.linspace(PHI_IN, PHI_IN - TURN, round(TURN) + 1))
    arc = (RADIUS + offset) * np.column_stack([np.cos(phi), np.sin(phi)])
    heading = phi[0] - np.pi / 2
    start = arc[0] - APPROACH * np.array([np.cos(heading), np.sin(heading)])
    return LineString([start, *arc])


def _taper(x: np.ndarray) -> np.ndarray:
    """How far (0 to 1) the channel has widened round the island at ``x``: 0 at the split and
    the join, 1 along the branches' parallel run."""
    t = np.clip(np.minimum(SPLIT_X - x, x - JOIN_X) / TAPER, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * t)


def _below_bend() -> Polygon:
    """The water from the bend's exit west past the reach: the channel widens along the taper
    round the island and narrows again, minus the island."""
    x = np.linspace(0.0, DOMAIN[0] - WIDTH, round((WIDTH - DOMAIN[0]) / 5.0) + 1)
    t = _taper(x)
    (n_off, n_width), (s_off, s_width) = BRANCHES["north"], BRANCHES["south"]
    # Outer banks, and each branch's island side, as offsets north of the main line.
    north = WIDTH / 2 + (n_off + n_width / 2 - WIDTH / 2) * t
    south = -WIDTH / 2 + (s_off - s_width / 2 + WIDTH / 2) * t
    outline = Polygon(np.column_stack([np.r_[x, x[::-1]], -RADIUS + np.r_[north, south[::-1]]]))
    top, bottom = n_off * t - n_width / 2, s_off * t + s_width / 2
    split = top > bottom
    island = Polygon(
        np.column_stack(
            [np.r_[x[split], x[split][::-1]], -RADIUS + np.r_[top[split], bottom[split][::-1]]]
        )
    )
    rounded = island.buffer(-ISLAND_ROUNDING).buffer(ISLAND_ROUNDING)
    return outline.difference(rounded)


def _branch_line(branch: str, x0: float, x1: float, floor: float = 0.0) -> LineString:
    """A branch's centreline from ``x0`` west to ``x1``, at least ``floor`` metres off the
    main line."""
    offset, _ = BRANCHES[branch]
    x = np.linspace(x0, x1, round(abs(x1 - x0) / 5.0) + 1)
    y = -RADIUS + np.sign(offset) * np.maximum(floor, abs(offset) * _taper(x))
    return LineString(np.column_stack([x, y]))


def _band(branch: str, x0: float, x1: float) -> Polygon:
    """A band across a branch's parallel run from ``x0`` west to ``x1``, over its banks."""
    offset, width = BRANCHES[branch]
    half = width / 2 + 30.0
    return box(x1, -RADIUS + offset - half, x0, -RADIUS + offset + half)


def _pier() -> Polygon:
    """The pier: reaching from 10 m inside the outer bank to ``PIER[1]`` into the water."""
    width, length = PIER
    outer_bank = RADIUS + WIDTH / 2
    radial = box(outer_bank - length, -width / 2, outer_bank + 10.0, width / 2)
    return affinity.rotate(radial, PIER_PHI, origin=(0.0, 0.0))


def _build_local() -> tuple[Polygon, dict[str, Any], dict[str, Polygon], LineString]:
    domain = box(*DOMAIN)

    # Centrelines run past the domain, so clipping leaves straight open boundaries.
    river = shapely.union(_bend_line(0.0).buffer(WIDTH / 2), _below_bend())

    def channels(inset: float) -> Polygon:
        return river.buffer(-inset).intersection(domain)

    pier = _pier()
    water = channels(0.0).difference(pier)
    inner = _bend_line(INNER_LINE)
    run = (SPLIT_X - TAPER, JOIN_X + TAPER)  # the branches' parallel run, x

    def lane(branch: str) -> Polygon:
        # From the split, where the channel starts to widen, to past the reach's western end.
        line = _branch_line(branch, SPLIT_X, DOMAIN[0] - WIDTH, floor=LANE_GAP / 2 + 15.0)
        return line.buffer(15.0, cap_style="flat")

    regions = {
        "R1": domain.difference(channels(BANK_BAND)),
        "R2": pier.buffer(BANK_BAND, join_style="mitre"),
        "R3": substring(inner, ENTRY + 30.0, inner.length).buffer(20.0, cap_style="flat"),
        "R4": lane("north"),
        "R5": _band("north", run[0], run[0] - 40.0),
        "R6": lane("south"),
        "R7": _band("south", run[0], run[0] - 40.0),
    }
    regions = {k: shapely.normalize(g.intersection(domain)) for k, g in regions.items()}
    branches = {
        k: _branch_line(k, run[0] - 40.0, run[1])
        .buffer(width, cap_style="flat")
        .intersection(water)
        for k, (_, width) in BRANCHES.items()
    }
    launch = LineString([_bend_line(side).interpolate(ENTRY + 50.0) for side in (45.0, -45.0)])
    return water, regions, branches, launch


def _oxbow() -> Scenario:
    water, regions, branches, launch = _build_local()
    roles = {
        "R1": "banks and island",
        "R2": "pier on the outer bank",
        "R3": "mid-channel round the bend",
        "R4": "north lane / north branch centre",
        "R5": "north-branch mouth",
        "R6": "south lane / south branch centre",
        "R7": "south-branch mouth",
    }
    return Scenario(
        name="oxbow",
        title="River bend with a pier and an island (schematic, after Horseshoe Bend at Decker "
        "Island, Sacramento River): current faster than the motors",
        water=FRAME.feature(water, label="water"),
        reach=FRAME.feature(box(*DOMAIN), label="modelled reach"),
        regions=FRAME.regions(regions, roles),
        path_choices={
            "north": {"shore": ["R1", "R2", "R6", "R7"], "center": ["R3", "R4"]},
            "south": {"shore": ["R1", "R2", "R4", "R5"], "center": ["R3", "R6"]},
        },
        branches={k: FRAME.feature(g, label=k) for k, g in branches.items()},
        launch=FRAME.feature(launch, label="launch line"),
        # River discharge (m³/s) over a uniform 5 m depth: 0.8 m/s across the 150 m channel
        # at the mean, 0.93 m/s at peak ebb, 0.69 m/s in the low window. Looking downstream
        # the right (inner: west, then north) bank has ψ fraction 0, the left (outer) bank 1;
        # the island floats, so the potential flow splits round it by the branches' widths.
        flow={
            "discharge": 600.0,
            "tidal_amplitude": 100.0,
            "depth": 5.0,
            "banks": [
                {"position": FRAME.point(-300.0, 200.0), "fraction": 0.0},
                {"position": FRAME.point(500.0, -500.0), "fraction": 1.0},
            ],
        },
        tidal_windows=tidal_windows(),
        resolution=4.0,
        a_max=0.45,
        b_max=0.1,
        a_push=0.1,
        model_error=0.05,  # the demo's robust design (see app/core/scenarios/demo.py)
        # Below the demo's 200 s: with the position term of the V_shore margin (a cell nearer
        # the bank) the stress run of tests/core/test_bend_scenario.py passes 30/30 from 150 s
        # to 195 s and beaches 4-12 drifters at 200 s (seeds 0-2); 170 s keeps 25 s of room.
        shore_threshold=170.0,
        assignments={"north": 18, "south": 12},
    )


OXBOW = _oxbow()
