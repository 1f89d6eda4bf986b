"""Region algebra: a mission's water and labelled regions in metres, and the two target sets
``T_shore`` and ``T_center`` of a path choice as signed distances on the grid.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import shapely

from app.core.checks import parse_spacing
from app.core.errors import EmptyTarget, InvalidGeometry, InvalidInput
from app.core.geometry.geojson import (
    DEFAULT_MAX_VERTICES,
    POLYGON_TYPE_IDS,
    Polygonal,
    parse_outline,
    parse_regions,
    polygonal_part,
    project,
    require_valid,
)
from app.core.geometry.raster import signed_distance
from app.core.grid import Grid, utm_epsg_for

__all__ = ["DEFAULT_PADDING_CELLS", "MissionGeometry", "PathChoice", "PathTargets"]

DEFAULT_PADDING_CELLS = 4
"""Land margin around the water outline, in cells: keeps the shore inside the solver's stencils."""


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
        if shapely.get_type_id(self.water) not in POLYGON_TYPE_IDS or self.water.is_empty:
            raise InvalidGeometry("the water outline must be a non-empty Polygon or MultiPolygon")
        require_valid(self.water, "the water outline")
        if not isinstance(self.regions, Mapping):
            raise InvalidGeometry("regions must be a mapping of label to Polygon or MultiPolygon")
        for label, geom in self.regions.items():
            if not isinstance(label, str) or shapely.get_type_id(geom) not in POLYGON_TYPE_IDS:
                raise InvalidGeometry(f"region {label!r} must be a Polygon or MultiPolygon")
            require_valid(geom, f"region {label!r}")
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
        safe = polygonal_part(self.water.difference(self._union(choice.shore, where)))
        if safe.is_empty:
            raise InvalidGeometry(
                f"{where}: the shore regions {_names(choice.shore)} cover all the water; "
                "no safe water is left"
            )
        center = polygonal_part(self._union(choice.center, where).intersection(safe))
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
        return polygonal_part(shapely.union_all([self.regions[label] for label in labels]))


def _names(labels: Iterable[str]) -> str:
    return ", ".join(repr(label) for label in labels)
