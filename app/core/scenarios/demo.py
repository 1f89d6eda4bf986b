"""The demo mission: a schematic two-branch fork at the Walnut Grove junction.

Laid out like Fig. 4 of the paper around 38.24 N, 121.52 W: the Sacramento River arrives from
the north and splits into the main (west, Sacramento) branch, which takes most of the
discharge, and the side (east, Georgiana Slough) branch. Regions, in the paper's roles:

- ``R1`` banks: land plus a shallow band along every bank (always an obstacle);
- ``R6`` mid-channel target upstream of the split (a target for both path choices);
- ``R3`` the west lane centre, continuing down the main branch;
- ``R5`` the east lane centre, continuing down the side branch;
- ``R2`` a band across the mouth of the main branch; ``R4`` one across the side branch.

Path choices as in section III.C: *main* (west) ``T_shore = R1 ∪ R4 ∪ R5``,
``T_center = R6 ∪ R3``; *side* (east) ``T_shore = R1 ∪ R2 ∪ R3``, ``T_center = R6 ∪ R5``.
The geometry is built in local metres about the junction and published in WGS84 lon/lat, the
way an operator's drawing would arrive.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from app.core.scenarios.base import BANK_BAND, LocalFrame, Scenario, tidal_windows

__all__ = ["DEMO"]

FRAME = LocalFrame((-121.52, 38.24))  # the junction

# Channel centrelines in local metres (x east, y north) from the junction, and widths.
UPSTREAM = ((0.0, 1100.0), (0.0, 0.0))
MAIN = ((0.0, 0.0), (-560.0, -930.0))
SIDE = ((0.0, 0.0), (540.0, -900.0))
CENTRELINES = {"upstream": UPSTREAM, "main": MAIN, "side": SIDE}
WIDTH = {"upstream": 180.0, "main": 160.0, "side": 110.0}
DOMAIN = (-600.0, -700.0, 600.0, 850.0)  # xmin, ymin, xmax, ymax of the modelled reach


def _along(line: tuple[tuple[float, float], ...], start: float, end: float) -> LineString:
    """The piece of a straight centreline between two distances from its first point."""
    (x0, y0), (x1, y1) = line
    length = np.hypot(x1 - x0, y1 - y0)
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    return LineString([(x0 + ux * start, y0 + uy * start), (x0 + ux * end, y0 + uy * end)])


def _lane(upstream_x: float, branch: tuple, half_width: float) -> Polygon:
    """A lane centre: down the approach at ``upstream_x``, then along a branch centreline."""
    lane = LineString(
        [(upstream_x, 360.0), (upstream_x, 40.0), *_along(branch, 220.0, 1400.0).coords]
    )
    return lane.buffer(half_width, cap_style="flat", join_style="round")


def _mouth_band(branch: tuple, start: float, end: float, width: float) -> Polygon:
    return _along(branch, start, end).buffer(width / 2, cap_style="flat")


def _build_local() -> tuple[Polygon, dict[str, Any], dict[str, Polygon], LineString]:
    domain = box(*DOMAIN)

    def channels(inset: float) -> Polygon:
        # Centrelines run past the domain, so clipping leaves straight open boundaries.
        pieces = [LineString(c).buffer(WIDTH[k] / 2 - inset) for k, c in CENTRELINES.items()]
        return shapely.union_all(pieces).intersection(domain)

    water = channels(0.0)
    regions = {
        "R1": domain.difference(channels(BANK_BAND)),
        "R2": _mouth_band(MAIN, 150.0, 200.0, WIDTH["main"] + 60.0),
        "R3": _lane(-45.0, MAIN, 18.0),
        "R4": _mouth_band(SIDE, 140.0, 190.0, WIDTH["side"] + 60.0),
        "R5": _lane(45.0, SIDE, 15.0),
        "R6": LineString([(0.0, 820.0), (0.0, 420.0)]).buffer(22.0, cap_style="flat"),
    }
    regions = {k: shapely.normalize(g.intersection(domain)) for k, g in regions.items()}
    branches = {
        "main": _along(MAIN, 350.0, 1400.0)
        .buffer(WIDTH["main"], cap_style="flat")
        .intersection(water),
        "side": _along(SIDE, 350.0, 1400.0)
        .buffer(WIDTH["side"], cap_style="flat")
        .intersection(water),
    }
    launch = LineString([(-60.0, 800.0), (60.0, 800.0)])
    return water, regions, branches, launch


def _demo() -> Scenario:
    water, regions, branches, launch = _build_local()
    roles = {
        "R1": "banks",
        "R2": "main-branch mouth",
        "R3": "west lane / main branch centre",
        "R4": "side-branch mouth",
        "R5": "east lane / side branch centre",
        "R6": "mid-channel upstream",
    }
    return Scenario(
        name="demo",
        title="Walnut Grove fork (schematic): Sacramento River and Georgiana Slough",
        water=FRAME.feature(water, label="water"),
        reach=FRAME.feature(box(*DOMAIN), label="modelled reach"),
        regions=FRAME.regions(regions, roles),
        path_choices={
            "main": {"shore": ["R1", "R4", "R5"], "center": ["R6", "R3"]},
            "side": {"shore": ["R1", "R2", "R3"], "center": ["R6", "R5"]},
        },
        branches={k: FRAME.feature(g, label=k) for k, g in branches.items()},
        launch=FRAME.feature(launch, label="launch line"),
        # River discharge (m³/s) over a uniform 4 m depth: about 0.5 m/s across the 180 m
        # approach at the mean; the main branch takes 70 %. Looking downstream the right
        # (west) bank has ψ fraction 0, the left (east) bank 1, the tongue the main share.
        flow={
            "discharge": 360.0,
            "tidal_amplitude": 120.0,
            "depth": 4.0,
            "banks": [
                {"position": FRAME.point(-450.0, 600.0), "fraction": 0.0},
                {"position": FRAME.point(450.0, 600.0), "fraction": 1.0},
                {"position": FRAME.point(0.0, -550.0), "fraction": 0.7},
            ],
        },
        tidal_windows=tidal_windows(),
        resolution=4.0,
        a_max=0.45,
        b_max=0.1,
        a_push=0.1,
        # Robust design (issue 12): the solves fold in a model error of 0.05 m/s, so the push
        # toward a bank is 0.15 m/s and the drifter outruns 0.15 m/s (a wind half again the
        # design b̄, or the current that much off). The danger threshold keeps D as wide as the
        # paper's 300 s at 0.1 m/s (about 30 m): 300 s at 0.15 m/s would make nearly all of
        # the 110 m side branch danger and leave no centre target clear of it there.
        model_error=0.05,
        shore_threshold=200.0,
        assignments={"main": 20, "side": 10},
    )


DEMO = _demo()
