"""What every shipped scenario is made of: the :class:`Scenario` record and how its geometry,
drawn in local metres about a point of the river, is published in WGS84 lon/lat."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import shapely
from pyproj import Transformer
from shapely.geometry import Point, mapping

from app.core.grid import utm_epsg_for

__all__ = [
    "BANK_BAND",
    "SCENARIO_EPOCH",
    "TIDAL_WINDOWS",
    "LocalFrame",
    "Scenario",
    "tidal_windows",
]

BANK_BAND = 8.0
"""Shallow water along the banks counted as shore, m."""

SCENARIO_EPOCH = "2026-12-01T00:00:00Z"
"""The shipped scenarios' tidal reference: the UTC instant of phase 0° (peak ebb discharge) of
their M2 tide (period :data:`~app.core.flow.tide.T_M2`, 12.42 h). A stated, made-up instant:
the scenarios' rivers are drawn, not gauged."""

TIDAL_WINDOWS = 4
"""Windows per tidal cycle of the shipped scenarios, each 90° of phase (3.1 h) wide. Each costs
a policy solve per path choice; within a window the discharge differs from the one at its
centre, which its current is solved for, by up to 23.6 % on the demo (360 ± 120 m³/s: at the
edges of the 90° and 270° windows) and 11.8 % on the oxbow (600 ± 100 m³/s); 6 windows would
still leave 20.0 % and 9.1 %, 12 windows 9.6 % and 4.4 %."""


@dataclass(frozen=True)
class Scenario:
    """A complete mission description: geometry (GeoJSON, lon/lat) and parameters (SI).

    ``reach`` is the rectangle modelled: the water crosses its edges only at the channel's
    open ends, where the current enters and leaves.
    """

    name: str
    title: str
    water: dict[str, Any]
    reach: dict[str, Any]
    regions: dict[str, Any]
    path_choices: dict[str, dict[str, list[str]]]
    branches: dict[str, dict[str, Any]]
    launch: dict[str, Any]
    flow: dict[str, Any]
    tidal_windows: list[dict[str, Any]]
    resolution: float
    a_max: float
    b_max: float
    a_push: float
    model_error: float = 0.0
    center_threshold: float = 8.0
    shore_threshold: float = 300.0
    assignments: dict[str, int] = field(default_factory=dict)
    tidal_epoch: str = SCENARIO_EPOCH


@dataclass(frozen=True)
class LocalFrame:
    """Local metres (x east, y north) about ``origin`` (lon, lat degrees), in its UTM zone.

    A scenario is laid out here and published in lon/lat, the way an operator's drawing
    would arrive.
    """

    origin: tuple[float, float]

    @cached_property
    def _centre_and_back(self) -> tuple[tuple[float, float], Transformer]:
        epsg = utm_epsg_for(*self.origin)
        centre = Transformer.from_crs(4326, epsg, always_xy=True).transform(*self.origin)
        return centre, Transformer.from_crs(epsg, 4326, always_xy=True)

    def feature(self, geom, **properties) -> dict[str, Any]:
        """A GeoJSON Feature (lon/lat, 7 decimals) of a local geometry."""
        (cx, cy), back = self._centre_and_back

        def to_lonlat(coords: np.ndarray) -> np.ndarray:
            lon, lat = back.transform(coords[:, 0] + cx, coords[:, 1] + cy)
            return np.round(np.column_stack([lon, lat]), 7)

        # A JSON round trip turns shapely's tuples into the lists a parsed document has.
        geometry = json.loads(json.dumps(mapping(shapely.transform(geom, to_lonlat))))
        return {"type": "Feature", "properties": properties, "geometry": geometry}

    def point(self, x: float, y: float) -> list[float]:
        """``[lon, lat]`` of a local point."""
        return self.feature(Point(x, y))["geometry"]["coordinates"]

    def regions(self, regions: dict[str, Any], roles: dict[str, str]) -> dict[str, Any]:
        """The FeatureCollection of labelled local regions, each with its role."""
        return {
            "type": "FeatureCollection",
            "features": [self.feature(g, label=k, role=roles[k]) for k, g in regions.items()],
        }


def tidal_windows(count: int = TIDAL_WINDOWS) -> list[dict[str, Any]]:
    """The windows the shipped scenarios are solved for, keyed to tidal phase (degrees of the
    M2 cycle from the scenario's ``tidal_epoch``, see :func:`~app.core.flow.tide.tidal_phase`):
    ``count`` equal ranges covering the whole cycle, the first centred on 0° (peak ebb), each
    window's current solved for the discharge at its centre phase ``phase``.

    With 4: ``ebb`` 315°–45° (centre 0°, the largest discharge), ``falling`` 45°–135°,
    ``low`` 135°–225° (centre 180°, the smallest: peak flood), ``rising`` 225°–315°.
    """
    names = {4: ("ebb", "falling", "low", "rising")}.get(count)
    width = 360.0 / count
    windows = []
    for k in range(count):
        centre = k * width
        windows.append({
            "name": names[k] if names else f"phase-{centre:g}",
            "validity": {
                "kind": "tidal_phase",
                "start": (centre - width / 2) % 360.0,
                "end": (centre + width / 2) % 360.0,
            },
            "phase": centre,
        })  # fmt: skip
    return windows
