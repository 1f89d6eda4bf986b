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
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import contourpy
import numpy as np
import shapely
from numba import njit

from app.core.checks import parse_spacing
from app.core.errors import EmptyTarget, InvalidArray, InvalidGeometry, InvalidInput
from app.core.grid import Grid, lonlat_to_xy, utm_epsg_for

__all__ = [
    "DEFAULT_MAX_VERTICES",
    "DEFAULT_PADDING_CELLS",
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

Polygonal = shapely.Polygon | shapely.MultiPolygon

DEFAULT_MAX_VERTICES = 100_000
"""Most positions one GeoJSON document may hold; bounds the work a hostile upload can cause."""

DEFAULT_PADDING_CELLS = 4
"""Land margin around the water outline, in cells: keeps the shore inside the solver's stencils."""

MAX_LABEL_LENGTH = 64

_GEOJSON_GEOMETRIES = frozenset(
    {"Point", "MultiPoint", "LineString", "MultiLineString", "GeometryCollection"}
)
_POLYGON_TYPE_IDS = (3, 6)  # shapely type ids of Polygon and MultiPolygon
_TILE = 16  # cells per side of the tiles the distance transform gathers candidate segments for
_COORDINATE_DECIMALS = 7  # about 1 cm in lon/lat


# --------------------------------------------------------------------------------------------
# GeoJSON parsing and validation


def parse_regions(
    obj: Mapping[str, Any], *, max_vertices: int = DEFAULT_MAX_VERTICES
) -> dict[str, Polygonal]:
    """Labelled polygons (lon/lat) of a GeoJSON FeatureCollection or Feature.

    Parameters
    ----------
    obj : mapping
        Parsed GeoJSON: a ``FeatureCollection`` of Polygon/MultiPolygon Features, or one
        ``Feature``. Each Feature carries its label in ``properties.label`` (or
        ``properties.name``). Rings may wind either way; a third coordinate is ignored.
    max_vertices : int
        Most positions accepted in the whole document.

    Returns
    -------
    dict
        Label → shapely Polygon or MultiPolygon in lon/lat degrees, in document order.

    Raises
    ------
    InvalidGeometry
        Naming the region (label, or feature index) and the problem: wrong GeoJSON type,
        missing or duplicate label, unclosed/empty/degenerate ring, non-finite or out-of-range
        coordinate, self-intersection (with the location GEOS reports), too many vertices.
    """
    budget = _Budget(max_vertices)
    regions: dict[str, Polygonal] = {}
    index_of: dict[str, int] = {}
    for k, feature in _features(obj, "regions", bare_geometry=False):
        label = _label(feature, k)
        where = f"region {label!r} (feature {k})"
        if label in regions:
            raise InvalidGeometry(
                f"{where}: label {label!r} is already used by feature {index_of[label]}; "
                "region labels must be unique"
            )
        regions[label] = _polygonal(feature.get("geometry"), where, budget)
        index_of[label] = k
    return regions


def parse_outline(
    obj: Mapping[str, Any],
    *,
    name: str = "water outline",
    max_vertices: int = DEFAULT_MAX_VERTICES,
) -> Polygonal:
    """One polygonal area (lon/lat) from a GeoJSON geometry, Feature or FeatureCollection.

    The members of a collection are merged (their union), so a river drawn in pieces is one
    outline. ``name`` is how messages refer to it. Raises :class:`InvalidGeometry` as
    :func:`parse_regions` does.
    """
    budget = _Budget(max_vertices)
    if isinstance(obj, Mapping) and obj.get("type") in ("Polygon", "MultiPolygon"):
        return _polygonal(obj, name, budget)
    parts = [
        _polygonal(feature.get("geometry"), f"{name} (feature {k})", budget)
        for k, feature in _features(obj, name, bare_geometry=True)
    ]
    if not parts:
        raise InvalidGeometry(f"{name} has no polygon; draw the water as a Polygon")
    return _polygonal_part(shapely.union_all(parts)) if len(parts) > 1 else parts[0]


def project(geom: shapely.Geometry, epsg: int) -> shapely.Geometry:
    """The geometry with lon/lat degrees replaced by metres of the projected CRS ``epsg``."""

    def forward(coords: np.ndarray) -> np.ndarray:
        x, y = lonlat_to_xy(coords[:, 0], coords[:, 1], epsg)
        return np.column_stack([x, y])

    return shapely.transform(geom, forward)


class _Budget:
    """Counts positions across one document so a huge upload fails before it costs much."""

    def __init__(self, limit: int) -> None:
        if isinstance(limit, bool) or not isinstance(limit, int) or limit < 4:
            raise InvalidInput(f"max_vertices must be an integer >= 4, got {limit!r}")
        self.limit = limit
        self.left = limit

    def take(self, n: int, where: str) -> None:
        self.left -= n
        if self.left < 0:
            raise InvalidGeometry(
                f"{where}: the document holds more than {self.limit:,} positions; "
                "simplify the outlines"
            )


def _features(
    obj: Mapping[str, Any], what: str, *, bare_geometry: bool
) -> Iterable[tuple[int, Mapping[str, Any]]]:
    if not isinstance(obj, Mapping):
        raise InvalidGeometry(f"{what} must be a GeoJSON object, got {type(obj).__name__}")
    kind = obj.get("type")
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise InvalidGeometry(f"{what}: a FeatureCollection needs a 'features' list")
    elif kind == "Feature":
        features = [obj]
    elif kind in ("Polygon", "MultiPolygon") and not bare_geometry:
        raise InvalidGeometry(
            f"{what}: a bare {kind} has no label; wrap it in a Feature with properties.label"
        )
    else:
        raise InvalidGeometry(
            f"{what}: expected a GeoJSON FeatureCollection or Feature, got type {kind!r}"
        )
    for k, feature in enumerate(features):
        if not isinstance(feature, Mapping) or feature.get("type") != "Feature":
            got = feature.get("type") if isinstance(feature, Mapping) else type(feature).__name__
            raise InvalidGeometry(f"{what}: feature {k} is not a GeoJSON Feature (got {got!r})")
        yield k, feature


def _label(feature: Mapping[str, Any], k: int) -> str:
    properties = feature.get("properties")
    if properties is None:
        properties = {}
    if not isinstance(properties, Mapping):
        raise InvalidGeometry(f"feature {k}: properties must be an object")
    label = properties.get("label")
    if label is None:
        label = properties.get("name")
    if label is None:
        raise InvalidGeometry(
            f'feature {k} has no label: set properties.label (or properties.name), e.g. "R1"'
        )
    if not isinstance(label, str) or not label.strip():
        raise InvalidGeometry(f"feature {k}: the label must be a non-empty string, got {label!r}")
    label = label.strip()
    if any(ord(c) < 32 or ord(c) == 127 for c in label):
        raise InvalidGeometry(f"feature {k}: the label {label!r} contains control characters")
    if len(label) > MAX_LABEL_LENGTH:
        raise InvalidGeometry(
            f"feature {k}: the label is {len(label)} characters long; at most "
            f"{MAX_LABEL_LENGTH} are allowed"
        )
    return label


def _polygonal(geometry: Any, where: str, budget: _Budget) -> Polygonal:
    if geometry is None:
        raise InvalidGeometry(f"{where} has no geometry")
    if not isinstance(geometry, Mapping):
        raise InvalidGeometry(f"{where}: the geometry must be a GeoJSON object")
    kind = geometry.get("type")
    coords = geometry.get("coordinates")
    if kind == "Polygon":
        geom = _polygon(coords, where, budget)
    elif kind == "MultiPolygon":
        if not isinstance(coords, list) or not coords:
            raise InvalidGeometry(f"{where}: a MultiPolygon needs a non-empty list of polygons")
        geom = shapely.MultiPolygon(
            [_polygon(p, f"{where}, polygon {n}", budget) for n, p in enumerate(coords)]
        )
    elif kind in _GEOJSON_GEOMETRIES:
        raise InvalidGeometry(
            f"{where}: geometry type {kind} is not supported; draw a Polygon or MultiPolygon"
        )
    else:
        raise InvalidGeometry(f"{where}: unknown geometry type {kind!r}")
    _require_valid(geom, where)
    return geom


def _polygon(rings: Any, where: str, budget: _Budget) -> shapely.Polygon:
    if not isinstance(rings, list) or not rings:
        raise InvalidGeometry(f"{where}: a Polygon needs a non-empty list of rings")
    shell = _ring(rings[0], f"{where}, exterior ring", budget)
    holes = [_ring(r, f"{where}, hole {h}", budget) for h, r in enumerate(rings[1:], start=1)]
    return shapely.Polygon(shell, holes)


def _ring(ring: Any, where: str, budget: _Budget) -> np.ndarray:
    if not isinstance(ring, list | tuple):
        raise InvalidGeometry(f"{where} must be a list of [lon, lat] positions")
    n = len(ring)
    if n == 0:
        raise InvalidGeometry(f"{where} is empty")
    budget.take(n, where)
    try:
        arr = np.asarray(ring)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim != 2 or arr.shape[1] not in (2, 3) or arr.dtype.kind not in "iuf":
        raise InvalidGeometry(
            f"{where}: every position must be [lon, lat] (or [lon, lat, alt]) numbers"
        )
    arr = arr[:, :2].astype(np.float64)
    finite = np.isfinite(arr).all(axis=1)
    if not finite.all():
        k = int(np.flatnonzero(~finite)[0])
        raise InvalidGeometry(f"{where}: position {k} {arr[k].tolist()} is not finite")
    for axis, name, limit in ((0, "longitude", 180.0), (1, "latitude", 90.0)):
        out = np.abs(arr[:, axis]) > limit
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise InvalidGeometry(
                f"{where}: position {k} has {name} {arr[k, axis]} outside [-{limit:g}, {limit:g}]"
            )
    if n < 4:
        raise InvalidGeometry(
            f"{where} has {n} position(s); a closed ring needs at least 4 (RFC 7946 §3.1.6)"
        )
    if not np.array_equal(arr[0], arr[-1]):
        raise InvalidGeometry(
            f"{where} is not closed: its first position {arr[0].tolist()} differs from its last "
            f"{arr[-1].tolist()} (RFC 7946 §3.1.6)"
        )
    local = arr - arr[0]
    extent = float(np.ptp(local, axis=0).max())
    twice_area = abs(float(np.sum(local[:-1, 0] * local[1:, 1] - local[1:, 0] * local[:-1, 1])))
    if extent == 0.0 or twice_area <= 1e-12 * extent * extent:
        raise InvalidGeometry(f"{where} is degenerate: it encloses no area")
    return arr


def _require_valid(geom: shapely.Geometry, where: str) -> None:
    reason = shapely.is_valid_reason(geom)
    if reason != "Valid Geometry":
        raise InvalidGeometry(f"{where} is not a valid polygon: {reason}")


def _polygonal_part(geom: shapely.Geometry) -> Polygonal:
    """The areal part of an overlay result (dropping the lines and points where sets touch)."""
    if shapely.get_type_id(geom) in _POLYGON_TYPE_IDS:
        return geom
    parts = shapely.get_parts(geom)
    keep = parts[np.isin(shapely.get_type_id(parts), _POLYGON_TYPE_IDS)]
    merged = shapely.union_all(keep)
    return merged if shapely.get_type_id(merged) in _POLYGON_TYPE_IDS else shapely.MultiPolygon()


# --------------------------------------------------------------------------------------------
# Mission geometry and region algebra


@dataclass(frozen=True)
class PathChoice:
    """Which regions make the shore and the center set of one policy (paper §IV, Fig. 4).

    Attributes
    ----------
    name : str
        How the choice is called, e.g. ``"west"``.
    shore : tuple of str
        Labels whose union, with all land, is ``T_shore`` (may be empty: land only).
    center : tuple of str
        Labels whose union, minus ``T_shore``, is ``T_center`` (at least one).
    """

    name: str
    shore: tuple[str, ...]
    center: tuple[str, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise InvalidGeometry(f"a path choice needs a non-empty name, got {self.name!r}")
        where = f"path choice {self.name!r}"
        for field in ("shore", "center"):
            labels = getattr(self, field)
            if isinstance(labels, str) or not isinstance(labels, Iterable):
                raise InvalidGeometry(f"{where}: {field} must be a list of region labels")
            labels = tuple(labels)
            if not all(isinstance(label, str) for label in labels):
                raise InvalidGeometry(f"{where}: {field} labels must be strings, got {labels!r}")
            object.__setattr__(self, field, tuple(dict.fromkeys(labels)))
        if not self.center:
            raise InvalidGeometry(f"{where}: center needs at least one region label")
        both = [label for label in self.center if label in self.shore]
        if both:
            raise InvalidGeometry(
                f"{where}: region(s) {_names(both)} are in both shore and center; "
                "a region is either avoided or aimed for"
            )


@dataclass(frozen=True, eq=False)
class PathTargets:
    """The two sets of one path choice on a grid, ready for the MTTR solver.

    ``V_shore`` is solved with target ``shore_sdf``; ``V_center`` with target ``center_sdf``
    and obstacle ``shore_sdf`` (they are disjoint, as the solver requires).

    Attributes
    ----------
    choice : PathChoice
    safe : Polygon or MultiPolygon
        The safe set ``C``, complement of ``T_shore``: water minus the shore regions, metres.
    center : Polygon or MultiPolygon
        ``T_center`` in metres, inside ``safe``.
    shore_sdf, center_sdf : ndarray of float64, shape (ny, nx)
        Signed distance to ``T_shore`` and ``T_center``, metres, negative inside.
    """

    choice: PathChoice
    safe: Polygonal
    center: Polygonal
    shore_sdf: np.ndarray
    center_sdf: np.ndarray

    @property
    def shore_mask(self) -> np.ndarray:
        """``T_shore`` cells, bool (ny, nx)."""
        return self.shore_sdf <= 0.0

    @property
    def center_mask(self) -> np.ndarray:
        """``T_center`` cells, bool (ny, nx)."""
        return self.center_sdf <= 0.0


@dataclass(frozen=True, eq=False)
class MissionGeometry:
    """A mission's water outline and labelled regions, projected to one metric CRS.

    Attributes
    ----------
    epsg : int
        The projected CRS of every geometry here (the mission's UTM zone).
    water : Polygon or MultiPolygon
        The river: the domain. Everything outside it is land and belongs to ``T_shore``.
    regions : mapping of str to Polygon or MultiPolygon
        Label → region, read-only, in metres.
    """

    epsg: int
    water: Polygonal
    regions: Mapping[str, Polygonal]

    def __post_init__(self) -> None:
        if shapely.get_type_id(self.water) not in _POLYGON_TYPE_IDS or self.water.is_empty:
            raise InvalidGeometry("the water outline must be a non-empty Polygon or MultiPolygon")
        _require_valid(self.water, "the water outline")
        if not isinstance(self.regions, Mapping):
            raise InvalidGeometry("regions must be a mapping of label to Polygon or MultiPolygon")
        for label, geom in self.regions.items():
            if not isinstance(label, str) or shapely.get_type_id(geom) not in _POLYGON_TYPE_IDS:
                raise InvalidGeometry(f"region {label!r} must be a Polygon or MultiPolygon")
            _require_valid(geom, f"region {label!r}")
        object.__setattr__(self, "regions", MappingProxyType(dict(self.regions)))

    @classmethod
    def from_geojson(
        cls,
        water: Mapping[str, Any],
        regions: Mapping[str, Any] | None = None,
        *,
        epsg: int | None = None,
        max_vertices: int = DEFAULT_MAX_VERTICES,
    ) -> MissionGeometry:
        """Parse, validate and project a mission drawn in lon/lat.

        Parameters
        ----------
        water : mapping
            GeoJSON geometry, Feature or FeatureCollection of the river (see
            :func:`parse_outline`).
        regions : mapping, optional
            GeoJSON FeatureCollection of labelled regions (see :func:`parse_regions`).
        epsg : int, optional
            Projected CRS to use; by default the UTM zone of the water outline's centroid.
        max_vertices : int
            Most positions accepted in each of the two documents.
        """
        water_ll = parse_outline(water, max_vertices=max_vertices)
        regions_ll = {} if regions is None else parse_regions(regions, max_vertices=max_vertices)
        if epsg is None:
            centroid = water_ll.centroid
            epsg = utm_epsg_for(centroid.x, centroid.y)
        projected = {label: project(g, epsg) for label, g in regions_ll.items()}
        return cls(epsg, project(water_ll, epsg), projected)

    def grid(
        self,
        resolution: float | tuple[float, float],
        *,
        padding: float | None = None,
        max_cells: int | None = None,
    ) -> Grid:
        """The mission grid: the water's bounding box, padded, at ``resolution`` metres.

        ``padding`` defaults to :data:`DEFAULT_PADDING_CELLS` cells; ``max_cells`` is the
        caller's limit (raises :class:`~app.core.errors.GridTooLarge`).
        """
        dx, dy = parse_spacing(resolution)
        if padding is None:
            padding = DEFAULT_PADDING_CELLS * max(dx, dy)
        return Grid.covering(self.water.bounds, (dx, dy), padding, self.epsg, max_cells=max_cells)

    def union(self, labels: Iterable[str]) -> Polygonal:
        """Union of the named regions, metres (empty for no label).

        Raises :class:`InvalidGeometry` listing unknown labels and the known ones.
        """
        return self._union(tuple(labels), "union")

    def targets(self, choice: PathChoice, grid: Grid) -> PathTargets:
        """``T_shore`` and ``T_center`` of a path choice as signed distances on ``grid``.

        ``T_shore`` = land ∪ shore regions, i.e. the complement of ``C`` = water minus the shore
        regions; ``T_center`` = center regions ∩ ``C``.

        Raises
        ------
        InvalidGeometry
            Unknown labels, nothing safe left, or center regions entirely outside ``C``.
        EmptyTarget
            ``T_center`` contains no cell centre of ``grid`` (too small for the resolution).
        """
        if grid.epsg != self.epsg:
            raise InvalidInput(
                f"the grid is in EPSG:{grid.epsg} but the mission in EPSG:{self.epsg}"
            )
        where = f"path choice {choice.name!r}"
        safe = _polygonal_part(self.water.difference(self._union(choice.shore, where)))
        if safe.is_empty:
            raise InvalidGeometry(
                f"{where}: the shore regions {_names(choice.shore)} cover all the water; "
                "no safe water is left"
            )
        center = _polygonal_part(self._union(choice.center, where).intersection(safe))
        if center.is_empty:
            raise InvalidGeometry(
                f"{where}: the center regions {_names(choice.center)} lie entirely on land or "
                "inside shore regions"
            )
        # T_shore is the complement of C, so its signed distance is C's, negated (exact, and
        # no frame is needed around the land).
        shore_sdf = -signed_distance(safe, grid)
        center_sdf = signed_distance(center, grid)
        # A cell centre exactly on a boundary that T_center shares with T_shore lies in both
        # closed sets; the solver needs them disjoint, so such a centre goes to the shore.
        shared = (shore_sdf <= 0.0) & (center_sdf <= 0.0)
        center_sdf[shared] = np.finfo(np.float64).tiny
        if not np.any(center_sdf <= 0.0):
            raise EmptyTarget(
                f"{where}: T_center contains no cell centre of the {grid.dx:g} × {grid.dy:g} m "
                "grid; draw the center regions larger or use a finer resolution"
            )
        return PathTargets(choice, safe, center, shore_sdf, center_sdf)

    def _union(self, labels: tuple[str, ...], where: str) -> Polygonal:
        unknown = [label for label in labels if label not in self.regions]
        if unknown:
            raise InvalidGeometry(
                f"{where}: unknown region label(s) {_names(unknown)}; the mission has "
                f"{_names(self.regions) if self.regions else 'no regions'}"
            )
        if not labels:
            return shapely.MultiPolygon()
        return _polygonal_part(shapely.union_all([self.regions[label] for label in labels]))


def _names(labels: Iterable[str]) -> str:
    return ", ".join(repr(label) for label in labels)


# --------------------------------------------------------------------------------------------
# Rasterization and signed distance


def rasterize(geom: shapely.Geometry, grid: Grid) -> np.ndarray:
    """Cells whose centre lies in the closed area ``geom`` (metres, in ``grid``'s CRS).

    Returns
    -------
    ndarray of bool, shape (ny, nx)
        True inside or on the boundary, so that ``mask == (signed_distance(geom) <= 0)``.

    ``geom`` is prepared in place (shapely caches a spatial index on it; its shape is unchanged).
    """
    if geom.is_empty:
        return np.zeros(grid.shape, dtype=bool)
    shapely.prepare(geom)
    X, Y = grid.meshgrid()
    return shapely.intersects_xy(geom, X, Y)


def signed_distance(geom: shapely.Geometry, grid: Grid) -> np.ndarray:
    """Exact signed distance from each cell centre to the boundary of the area ``geom``.

    Negative inside, positive outside, zero on the boundary; ``+inf`` everywhere for an empty
    geometry (no set to reach). The boundary keeps its true sub-cell position, which the MTTR
    solvers use instead of the half-cell staircase of a rasterized mask.

    Parameters
    ----------
    geom : Polygon or MultiPolygon
        Area in metres of ``grid``'s CRS.
    grid : Grid

    Returns
    -------
    ndarray of float64, shape (ny, nx)
        Metres.
    """
    if geom.is_empty:
        return np.full(grid.shape, np.inf)
    distance = _boundary_distance(geom, grid)
    return np.where(rasterize(geom, grid), -distance, distance)


def _boundary_distance(geom: shapely.Geometry, grid: Grid) -> np.ndarray:
    """Unsigned distance (m) from every cell centre to the nearest boundary segment, exactly.

    Per-point nearest-neighbour queries cost microseconds each, too slow for 10⁵–10⁶ cells, so
    candidates are gathered per tile of ``_TILE``² cells instead: if the tile centre ``c`` is at
    distance ``d_c`` from the boundary and every cell of the tile within ``r`` of ``c``, each
    cell's nearest segment lies within ``d_c + 2r`` of ``c``. Distances to those candidates are
    then computed by a compiled loop, in coordinates relative to the grid origin.
    """
    a, b = _segments(geom, grid.x0, grid.y0)
    tree = shapely.STRtree(shapely.linestrings(np.stack([a, b], axis=1)))
    ab = b - a
    ab2 = np.einsum("ij,ij->i", ab, ab)
    xs = grid.dx * np.arange(grid.nx)
    ys = grid.dy * np.arange(grid.ny)
    i0 = np.arange(0, grid.nx, _TILE)
    j0 = np.arange(0, grid.ny, _TILE)
    i1 = np.minimum(i0 + _TILE, grid.nx)
    j1 = np.minimum(j0 + _TILE, grid.ny)
    tile_j, tile_i = (
        g.ravel() for g in np.meshgrid(np.arange(len(j0)), np.arange(len(i0)), indexing="ij")
    )
    cx = 0.5 * (xs[i0] + xs[i1 - 1])[tile_i]
    cy = 0.5 * (ys[j0] + ys[j1 - 1])[tile_j]
    half_diagonal = 0.5 * np.hypot((xs[i1 - 1] - xs[i0])[tile_i], (ys[j1 - 1] - ys[j0])[tile_j])
    centres = shapely.points(cx, cy)
    (which, _), nearest = tree.query_nearest(centres, return_distance=True, all_matches=False)
    reach = np.empty(len(centres))
    reach[which] = nearest
    reach = (reach + 2.0 * half_diagonal) * (1.0 + 1e-9) + 1e-9
    tile_of, seg = tree.query(centres, predicate="dwithin", distance=reach)
    order = np.argsort(tile_of, kind="stable")
    tile_of, seg = tile_of[order], seg[order]
    starts = np.searchsorted(tile_of, np.arange(len(centres) + 1))
    out = np.empty(grid.shape)
    _tile_distances(
        xs, ys, i0[tile_i], i1[tile_i], j0[tile_j], j1[tile_j], cx, cy, starts, seg, a, ab, ab2, out
    )
    return out


@njit(cache=True)
def _tile_distances(xs, ys, col0, col1, row0, row1, cx, cy, starts, seg, a, ab, ab2, out):
    """``out[row, col]`` = distance from ``(xs[col], ys[row])`` to the nearest candidate segment.

    Tile ``t`` spans rows ``row0[t]:row1[t]`` and columns ``col0[t]:col1[t]`` around its centre
    ``c = (cx[t], cy[t])``; its candidates
    are ``seg[starts[t]:starts[t + 1]]``, segment ``s`` running from ``a[s]`` to ``a[s] + ab[s]``
    (``ab2[s] = |ab[s]|²``). Candidates are visited in order of their distance ``e`` to the
    tile centre ``c``; ``e - |p - c|`` bounds the distance from cell ``p`` from below, so the
    scan of a cell stops as soon as that bound exceeds the best distance found.
    """
    for t in range(len(starts) - 1):
        cand = seg[starts[t] : starts[t + 1]]
        to_centre = np.empty(len(cand))
        for k in range(len(cand)):
            to_centre[k] = _point_segment_d2(cx[t], cy[t], a, ab, ab2, cand[k])
        order = np.argsort(to_centre)
        cand = cand[order]
        to_centre = np.sqrt(to_centre[order])
        for row in range(row0[t], row1[t]):
            py = ys[row]
            for col in range(col0[t], col1[t]):
                px = xs[col]
                offset = math.hypot(px - cx[t], py - cy[t])
                best = np.inf
                for k in range(len(cand)):
                    bound = to_centre[k] - offset
                    if bound > 0.0 and bound * bound >= best:
                        break
                    best = min(best, _point_segment_d2(px, py, a, ab, ab2, cand[k]))
                out[row, col] = math.sqrt(best)


@njit(cache=True, inline="always")
def _point_segment_d2(px, py, a, ab, ab2, s):
    """Squared distance from ``(px, py)`` to segment ``s``."""
    apx = px - a[s, 0]
    apy = py - a[s, 1]
    along = min(max((apx * ab[s, 0] + apy * ab[s, 1]) / ab2[s], 0.0), 1.0)
    ex = apx - along * ab[s, 0]
    ey = apy - along * ab[s, 1]
    return ex * ex + ey * ey


def _segments(geom: shapely.Geometry, x0: float, y0: float) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points, (M, 2) each, of every non-degenerate boundary segment, shifted."""
    rings = shapely.get_parts(shapely.boundary(geom))
    coords, ring_of = shapely.get_coordinates(rings, return_index=True)
    coords = coords - (x0, y0)
    a, b = coords[:-1], coords[1:]
    keep = (ring_of[:-1] == ring_of[1:]) & np.any(a != b, axis=1)
    return a[keep], b[keep]


# --------------------------------------------------------------------------------------------
# Contours to GeoJSON
#
# contourpy is the marching-squares engine matplotlib uses, available without matplotlib: it
# resolves saddle cells consistently, skips masked (NaN) cells, and assembles filled contours
# into outer rings with their holes, which is what GeoJSON polygons need. Writing that here
# would be a few hundred lines of fiddly code for no gain.


def contour_lines(
    field: np.ndarray,
    grid: Grid,
    levels: float | Sequence[float],
    *,
    properties: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Iso-lines ``field == level`` as GeoJSON in lon/lat, e.g. the ``V_center = 8 s`` line.

    Parameters
    ----------
    field : ndarray, shape (ny, nx)
        Values at cell centres; non-finite cells (NaN, ``inf`` = unreachable) are left out,
        so lines stop at them.
    grid : Grid
    levels : float or sequence of float
        One Feature per level.
    properties : mapping, optional
        Added to every Feature's properties (besides ``level``).

    Returns
    -------
    dict
        A FeatureCollection of MultiLineString Features (empty coordinates if a level is not
        crossed); closed lines repeat their first position.
    """
    generator = _contour_generator(grid.check_field(field), grid.xs, grid.ys)
    features = []
    for level in _levels(levels):
        lines = generator.lines(level)
        geometry = {"type": "MultiLineString", "coordinates": _lonlat_rings(lines, grid)}
        features.append(_feature(geometry, level, properties))
    return {"type": "FeatureCollection", "features": features}


def sublevel_polygons(
    field: np.ndarray,
    grid: Grid,
    level: float,
    *,
    properties: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The area ``field <= level`` as a GeoJSON MultiPolygon in lon/lat.

    For example ``L = {V_center <= 8 s}`` or ``{V_shore <= 300 s}``. Exteriors wind
    counter-clockwise and holes clockwise (RFC 7946 §3.1.6). Non-finite cells are left out.

    Returns
    -------
    dict
        A FeatureCollection with one MultiPolygon Feature (``properties.level`` = ``level``).
    """
    if np.ndim(level) != 0:
        raise InvalidInput(f"sublevel_polygons takes one level, got {level!r}")
    (level,) = _levels(level)
    field = grid.check_field(field)
    return _filled(field, grid.xs, grid.ys, grid, -np.inf, level, level, properties)


def mask_outline(
    mask: np.ndarray, grid: Grid, *, properties: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Outline of the True cells of a mask, as a GeoJSON MultiPolygon in lon/lat.

    The outline runs along the cell edges between True and False cells (corners are cut
    diagonally, as marching squares does) and along the grid's outer edge where the mask
    touches it.

    Returns
    -------
    dict
        A FeatureCollection with one MultiPolygon Feature.
    """
    mask = np.asarray(mask)
    if mask.shape != grid.shape or mask.dtype != bool:
        raise InvalidArray(
            f"mask must be a bool array of the grid's shape {grid.shape}, got {mask.dtype} "
            f"{mask.shape}"
        )
    # A ring of False cells one cell beyond the grid closes the outline on the outer edge.
    padded = np.pad(mask.astype(np.float64), 1)
    xs = grid.x0 + grid.dx * np.arange(-1, grid.nx + 1)
    ys = grid.y0 + grid.dy * np.arange(-1, grid.ny + 1)
    return _filled(padded, xs, ys, grid, 0.5, np.inf, None, properties)


def _filled(
    z: np.ndarray,
    xs: np.ndarray,
    ys: np.ndarray,
    grid: Grid,
    lower: float,
    upper: float,
    level: float | None,
    properties: Mapping[str, Any] | None,
) -> dict[str, Any]:
    points, offsets = _contour_generator(z, xs, ys).filled(lower, upper)
    polygons = []
    for pts, offs in zip(points, offsets, strict=True):
        rings = [pts[offs[k] : offs[k + 1]] for k in range(len(offs) - 1)]
        polygons.append(_lonlat_rings(rings, grid))
    geometry = {"type": "MultiPolygon", "coordinates": polygons}
    return {"type": "FeatureCollection", "features": [_feature(geometry, level, properties)]}


def _contour_generator(z: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> contourpy.ContourGenerator:
    return contourpy.contour_generator(
        xs,
        ys,
        np.ma.masked_invalid(z),
        name="serial",
        line_type=contourpy.LineType.Separate,
        fill_type=contourpy.FillType.OuterOffset,
    )


def _lonlat_rings(rings: Sequence[np.ndarray], grid: Grid) -> list[list[list[float]]]:
    """Lists of [lon, lat] positions (rounded to ~1 cm) of point arrays in grid metres."""
    if not rings:
        return []
    xy = np.concatenate(rings)
    lon, lat = grid.to_lonlat(xy[:, 0], xy[:, 1])
    lonlat = np.round(np.column_stack([lon, lat]), _COORDINATE_DECIMALS)
    ends = np.cumsum([len(r) for r in rings])[:-1]
    return [part.tolist() for part in np.split(lonlat, ends)]


def _feature(
    geometry: dict[str, Any], level: float | None, properties: Mapping[str, Any] | None
) -> dict[str, Any]:
    props: dict[str, Any] = {} if level is None else {"level": level}
    props.update(properties or {})
    return {"type": "Feature", "geometry": geometry, "properties": props}


def _levels(levels: float | Sequence[float]) -> list[float]:
    values = [levels] if np.ndim(levels) == 0 else list(np.ravel(levels))
    out = []
    for value in values:
        if isinstance(value, str | bytes):
            raise InvalidInput(f"a contour level must be a number, got {value!r}")
        try:
            level = float(value)
        except (TypeError, ValueError):
            raise InvalidInput(f"a contour level must be a number, got {value!r}") from None
        if not math.isfinite(level):
            raise InvalidInput(f"a contour level must be finite, got {level}")
        out.append(level)
    if not out:
        raise InvalidInput("no contour level given")
    return out
