"""GeoJSON in: labelled regions and outlines (RFC 7946, WGS84 lon/lat), validated, projected.

Every message names the region (label, or feature index) and what is wrong with it, and a
document's positions are counted as they are read, so a hostile upload fails before it costs
much.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import shapely

from app.core.errors import InvalidGeometry, InvalidInput
from app.core.grid import lonlat_to_xy

__all__ = [
    "DEFAULT_MAX_VERTICES",
    "MAX_LABEL_LENGTH",
    "Polygonal",
    "parse_outline",
    "parse_regions",
    "project",
]

Polygonal = shapely.Polygon | shapely.MultiPolygon

DEFAULT_MAX_VERTICES = 100_000
"""Most positions one GeoJSON document may hold; bounds the work a hostile upload can cause."""

MAX_LABEL_LENGTH = 64

_GEOJSON_GEOMETRIES = frozenset(
    {"Point", "MultiPoint", "LineString", "MultiLineString", "GeometryCollection"}
)
POLYGON_TYPE_IDS = (3, 6)  # shapely type ids of Polygon and MultiPolygon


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
    budget = Budget(max_vertices)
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
    budget = Budget(max_vertices)
    if isinstance(obj, Mapping) and obj.get("type") in ("Polygon", "MultiPolygon"):
        return _polygonal(obj, name, budget)
    parts = [
        _polygonal(feature.get("geometry"), f"{name} (feature {k})", budget)
        for k, feature in _features(obj, name, bare_geometry=True)
    ]
    if not parts:
        raise InvalidGeometry(f"{name} has no polygon; draw the water as a Polygon")
    return polygonal_part(shapely.union_all(parts)) if len(parts) > 1 else parts[0]


def project(geom: shapely.Geometry, epsg: int) -> shapely.Geometry:
    """The geometry with lon/lat degrees replaced by metres of the projected CRS ``epsg``."""

    def forward(coords: np.ndarray) -> np.ndarray:
        x, y = lonlat_to_xy(coords[:, 0], coords[:, 1], epsg)
        return np.column_stack([x, y])

    return shapely.transform(geom, forward)


class Budget:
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


def _polygonal(geometry: Any, where: str, budget: Budget) -> Polygonal:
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
    require_valid(geom, where)
    return geom


def _polygon(rings: Any, where: str, budget: Budget) -> shapely.Polygon:
    if not isinstance(rings, list) or not rings:
        raise InvalidGeometry(f"{where}: a Polygon needs a non-empty list of rings")
    shell = _ring(rings[0], f"{where}, exterior ring", budget)
    holes = [_ring(r, f"{where}, hole {h}", budget) for h, r in enumerate(rings[1:], start=1)]
    return shapely.Polygon(shell, holes)


def _ring(ring: Any, where: str, budget: Budget) -> np.ndarray:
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


def require_valid(geom: shapely.Geometry, where: str) -> None:
    reason = shapely.is_valid_reason(geom)
    if reason != "Valid Geometry":
        raise InvalidGeometry(f"{where} is not a valid polygon: {reason}")


def polygonal_part(geom: shapely.Geometry) -> Polygonal:
    """The areal part of an overlay result (dropping the lines and points where sets touch)."""
    if shapely.get_type_id(geom) in POLYGON_TYPE_IDS:
        return geom
    parts = shapely.get_parts(geom)
    keep = parts[np.isin(shapely.get_type_id(parts), POLYGON_TYPE_IDS)]
    merged = shapely.union_all(keep)
    return merged if shapely.get_type_id(merged) in POLYGON_TYPE_IDS else shapely.MultiPolygon()
