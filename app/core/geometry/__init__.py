"""Mission geometry: GeoJSON regions in, projected polygons, rasters and set algebra, contours out.

A mission is drawn as GeoJSON (RFC 7946) in WGS84 lon/lat: a water outline (the river polygon,
which bounds the domain) and labelled regions ``R1, R2, …`` (Features whose ``properties.label``
or ``properties.name`` names them). They are validated here, projected to the mission's UTM zone,
and turned into what the solvers take: boolean masks and signed distances in metres on a
:class:`~app.core.grid.Grid`. A :class:`PathChoice` picks the shore and center regions of one
policy, as in the paper's lane-splitting example (§IV, Fig. 4)::

    T_shore  ← R1 ∪ R4 ∪ R5 ∪ land        T_center ← (R6 ∪ R3) minus T_shore

Land, everything outside the water outline, always belongs to ``T_shore``. Results go back out
as GeoJSON contours in lon/lat.

One module per concern, all re-exported here: :mod:`~app.core.geometry.geojson` (parsing and
projection), :mod:`~app.core.geometry.regions` (region algebra and target sets),
:mod:`~app.core.geometry.raster` (masks, signed distance and its compiled kernel) and
:mod:`~app.core.geometry.contours` (fields to GeoJSON).
"""

from app.core.geometry.contours import contour_lines, mask_outline, sublevel_polygons
from app.core.geometry.geojson import (
    DEFAULT_MAX_VERTICES,
    MAX_LABEL_LENGTH,
    Polygonal,
    parse_outline,
    parse_regions,
    project,
)
from app.core.geometry.raster import rasterize, signed_distance
from app.core.geometry.regions import (
    DEFAULT_PADDING_CELLS,
    MissionGeometry,
    PathChoice,
    PathTargets,
)

__all__ = [
    "DEFAULT_MAX_VERTICES",
    "DEFAULT_PADDING_CELLS",
    "MAX_LABEL_LENGTH",
    "MissionGeometry",
    "PathChoice",
    "PathTargets",
    "Polygonal",
    "contour_lines",
    "mask_outline",
    "parse_outline",
    "parse_regions",
    "project",
    "rasterize",
    "signed_distance",
    "sublevel_polygons",
]
