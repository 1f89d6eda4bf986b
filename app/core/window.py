"""A tidal window: when it applies and its steady current on the mission grid.

A window spec's ``flow`` (see :mod:`app.core.spec`) is either ``synthetic``, a stream-function
solve on the modelled reach's water scaled by the window's tidal discharge
(:func:`synthetic_flow`), or ``file``, an uploaded model output read onto the water cells
(:func:`read_flow_file`). :func:`build_window` turns one spec into a :class:`TidalWindow`.
"""

from __future__ import annotations

import json
import re
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.core.checks import check_name
from app.core.errors import InvalidFlow
from app.core.flow import (
    ChannelDepth,
    StreamFlow,
    TidalDischarge,
    depth_from_points,
    read_csv_flow,
    read_netcdf_flow,
    stream_function_flow,
)
from app.core.geometry import MissionGeometry, rasterize
from app.core.grid import Grid
from app.core.onboard.format import Validity

__all__ = [
    "DEPTH_MODEL_KINDS",
    "FLOW_FORMATS",
    "MAX_DEPTH_POINTS",
    "BankPoint",
    "DepthPoint",
    "TidalWindow",
    "WindowTide",
    "build_window",
    "depth_model",
    "reach_cells",
    "read_flow_file",
    "synthetic_flow",
]

FLOW_FORMATS = ("csv", "netcdf")


@dataclass(frozen=True)
class BankPoint:
    """A point on one land piece and its stream-function fraction (see stream_function_flow)."""

    lon: float
    lat: float
    fraction: float


@dataclass(frozen=True)
class DepthPoint:
    """A measured water depth (m) at a WGS84 position."""

    lon: float
    lat: float
    depth: float


@dataclass(frozen=True, eq=False)
class WindowTide:
    """How a synthetic window's current was made: ``u = unit_u·Q(phase)`` (m/s), ``Q`` the
    tidal discharge at the window's ``phase`` (degrees); ``key`` names the unit solve (depth,
    banks, depth model), so windows of one unit flow and one discharge can be joined through
    time (``driftnav simulate --through-tide``)."""

    unit_u: np.ndarray
    unit_v: np.ndarray
    discharge: TidalDischarge
    phase: float
    key: str


@dataclass(frozen=True, eq=False)
class TidalWindow:
    """A steady current and when it applies; ``tide`` says how a synthetic current was made
    (None for a current read from a flow file)."""

    name: str
    validity: Validity
    u: np.ndarray
    v: np.ndarray
    tide: WindowTide | None = None


def reach_cells(grid: Grid, reach: tuple[float, float, float, float]) -> np.ndarray:
    """Cells whose centre lies in the modelled rectangle ``(xmin, ymin, xmax, ymax)``."""
    xmin, ymin, xmax, ymax = reach
    X, Y = grid.meshgrid()
    return (X >= xmin) & (X <= xmax) & (Y >= ymin) & (Y <= ymax)


def synthetic_flow(
    geometry: MissionGeometry,
    grid: Grid,
    reach: tuple[float, float, float, float],
    *,
    discharge: float,
    depth: float,
    banks: Sequence[BankPoint],
    depth_model: ChannelDepth | None = None,
    depth_points: Sequence[DepthPoint] = (),
) -> StreamFlow:
    """Stream-function current of the mission's water on ``grid`` (zero on land).

    The solve runs on the cells of the modelled rectangle ``reach`` (metres): the water enters
    and leaves where it crosses that rectangle's edges, and nowhere else. Without
    ``depth_model`` the depth is uniform ``depth`` (potential flow); with one, the depth per
    cell comes from the model (:class:`~app.core.flow.ChannelDepth`) on the reach's water;
    with ``depth_points`` instead, it is interpolated from them
    (:func:`~app.core.flow.depth_from_points`) and ``depth`` is not used.
    """
    inside = reach_cells(grid, reach)
    water = rasterize(geometry.water, grid) & inside
    rows = np.flatnonzero(inside.any(axis=1))
    cols = np.flatnonzero(inside.any(axis=0))
    if not water.any():
        raise InvalidFlow("the water outline covers no cell centre of the grid")
    r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    seeds = {}
    for bank in banks:
        x, y = grid.from_lonlat(bank.lon, bank.lat)
        row, col = (round(float(k)) for k in grid.fractional_index(x, y))
        if not (r0 <= row < r1 and c0 <= col < c1):
            raise InvalidFlow(
                f"bank point ({bank.lon}, {bank.lat}) lies outside the modelled reach; put it "
                "on the land next to the water"
            )
        seeds[(row - r0, col - c0)] = bank.fraction
    cells: float | np.ndarray | ChannelDepth = depth if depth_model is None else depth_model
    if depth_points:
        if depth_model is not None:
            raise InvalidFlow("give a depth model or depth points, not both")
        x, y = grid.from_lonlat(
            np.array([p.lon for p in depth_points]), np.array([p.lat for p in depth_points])
        )
        rows_, cols_ = grid.fractional_index(x, y)
        for k, p in enumerate(depth_points):
            if not (r0 - 0.5 <= rows_[k] <= r1 - 0.5 and c0 - 0.5 <= cols_[k] <= c1 - 0.5):
                raise InvalidFlow(
                    f"depth point {k} ({p.lon}, {p.lat}) lies outside the modelled reach"
                )
        cells = depth_from_points(
            water[r0:r1, c0:c1],
            grid.spacing,
            rows_ - r0,
            cols_ - c0,
            np.array([p.depth for p in depth_points], dtype=float),
        )
    block = stream_function_flow(water[r0:r1, c0:c1], grid.spacing, discharge, cells, seeds)
    u = np.zeros(grid.shape)
    v = np.zeros(grid.shape)
    u[r0:r1, c0:c1] = block.u
    v[r0:r1, c0:c1] = block.v
    psi = np.full((grid.ny + 1, grid.nx + 1), np.nan)
    psi[r0 : r1 + 1, c0 : c1 + 1] = block.psi
    cells = None
    if block.depth is not None:
        cells = np.full(grid.shape, np.nan)
        cells[r0:r1, c0:c1] = block.depth
    return StreamFlow(psi, u, v, grid.dx, grid.dy, cells, block.reference_depth)


def build_window(
    spec: Mapping[str, Any],
    geometry: MissionGeometry,
    grid: Grid,
    reach: tuple[float, float, float, float],
    flow_files: Mapping[str, bytes],
    unit_flows: dict[str, Any],
) -> TidalWindow:
    name = check_name(spec.get("name"), "window")
    validity = Validity(**spec["validity"])
    flow = spec["flow"]
    if flow["kind"] == "synthetic":
        banks = [BankPoint(*b["position"], b["fraction"]) for b in flow["banks"]]
        model = depth_model(flow, f"window {name!r}")
        points = model if isinstance(model, tuple) else ()
        # The solve is linear in the discharge: one unit solve serves every window alike.
        key = json.dumps([flow["depth"], flow["banks"], flow.get("depth_model")], sort_keys=True)
        if key not in unit_flows:
            unit_flows[key] = synthetic_flow(
                geometry,
                grid,
                reach,
                discharge=1.0,
                depth=flow["depth"],
                banks=banks,
                depth_model=model if isinstance(model, ChannelDepth) else None,
                depth_points=points,
            )
        phase = flow["phase"]
        if isinstance(phase, bool) or not isinstance(phase, int | float) or not 0 <= phase < 360:
            raise InvalidFlow(
                f"window {name!r}: phase must be degrees of the M2 cycle in [0, 360), got {phase!r}"
            )
        tide = TidalDischarge(flow["discharge"], flow["tidal_amplitude"])
        current = unit_flows[key].scaled(tide.at_phase(flow["phase"]))
        unit = unit_flows[key]
        made = WindowTide(unit.u, unit.v, tide, float(flow["phase"]), key)
        return TidalWindow(name, validity, current.u, current.v, made)
    if flow["kind"] == "file":
        data = flow_files.get(flow["sha256"])
        if data is None:
            raise InvalidFlow(f"window {name!r}: flow file {flow['sha256'][:12]}… is missing")
        water = rasterize(geometry.water, grid) & reach_cells(grid, reach)
        u, v = read_flow_file(
            data, flow["format"], grid, water, time=flow.get("time"), filename=flow.get("filename")
        )
        return TidalWindow(name, validity, u, v)
    raise InvalidFlow(f"window {name!r}: flow kind must be 'synthetic' or 'file'")


def read_flow_file(
    data: bytes,
    kind: str,
    grid: Grid,
    water: np.ndarray,
    *,
    time: str | None = None,
    filename: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Current ``(u, v)`` of an uploaded CSV or NetCDF file on the water cells of ``grid``.

    The readers take paths (NetCDF backends need a file), so the bytes go to a private
    temporary file first, named like the upload so messages name the file the user sent; it is
    removed before returning.
    """
    if kind not in FLOW_FORMATS:
        raise InvalidFlow(f"flow file format must be one of {FLOW_FORMATS}, got {kind!r}")
    default = f"flow.{'nc' if kind == 'netcdf' else 'csv'}"
    # A safe local name (ASCII, short) that still reads like the upload in messages.
    name = re.sub(r"[^A-Za-z0-9._-]", "_", Path(filename or default).name)[-100:]
    if not name.strip("._"):
        name = default
    with tempfile.TemporaryDirectory(prefix="driftnav-flow-") as tmp:
        path = Path(tmp) / name
        path.write_bytes(data)
        if kind == "csv":
            return read_csv_flow(path, grid, water)
        return read_netcdf_flow(path, grid, water, time=time)


DEPTH_MODEL_KINDS = ("channel", "points")
MAX_DEPTH_POINTS = 5000
"""Most measured depth points one synthetic flow may list."""
_DEPTH_MODEL_FIELDS = {
    "channel": {"kind", "bank_depth", "bend_shift"},
    "points": {"kind", "points"},
}


def depth_model(
    flow: Mapping[str, Any], where: str = "flow"
) -> ChannelDepth | tuple[DepthPoint, ...] | None:
    """What a synthetic flow spec's optional ``depth_model`` asks for: a
    :class:`ChannelDepth` (kind ``channel``; the flow's ``depth`` is the thalweg depth), the
    measured :class:`DepthPoint` s to interpolate (kind ``points``; ``depth`` is not used),
    or None for uniform depth (key absent or null)."""
    spec = flow.get("depth_model")
    if spec is None:
        return None
    if not isinstance(spec, Mapping) or spec.get("kind") not in DEPTH_MODEL_KINDS:
        raise InvalidFlow(
            f"{where}: depth_model must be an object with kind one of {DEPTH_MODEL_KINDS}, got "
            f"{str(spec)[:60]}"
        )
    unknown = sorted(set(spec) - _DEPTH_MODEL_FIELDS[spec["kind"]])
    if unknown:
        raise InvalidFlow(f"{where}: depth_model has unknown field(s) {unknown[:5]}")
    if spec["kind"] == "points":
        return _depth_points(spec.get("points"), where)
    if "bank_depth" not in spec:
        raise InvalidFlow(f"{where}: depth_model needs bank_depth (m, the depth at the banks)")
    for key in ("bank_depth", "bend_shift"):
        value = spec.get(key, 1.0)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidFlow(f"{where}: depth_model.{key} must be a number, got {value!r}")
    try:
        return ChannelDepth(
            flow["depth"], spec["bank_depth"], spec.get("bend_shift", 1.0)
        ).checked()
    except InvalidFlow as error:
        raise InvalidFlow(f"{where}: depth_model: {error}") from None


def _depth_points(points: Any, where: str) -> tuple[DepthPoint, ...]:
    if not isinstance(points, Sequence) or isinstance(points, str) or not points:
        raise InvalidFlow(f"{where}: depth_model.points must be a non-empty list of points")
    if len(points) > MAX_DEPTH_POINTS:
        raise InvalidFlow(
            f"{where}: depth_model.points lists {len(points):,} points; at most "
            f"{MAX_DEPTH_POINTS:,}"
        )
    out = []
    for k, point in enumerate(points):
        name = f"{where}: depth_model.points[{k}]"
        position = point.get("position") if isinstance(point, Mapping) else None
        value = point.get("depth") if isinstance(point, Mapping) else None
        if (
            not isinstance(position, Sequence)
            or len(position) != 2
            or not all(_is_number(c) and np.isfinite(c) for c in position)
        ):
            raise InvalidFlow(f"{name}.position must be [lon, lat] in degrees, got {position!r}")
        if not (_is_number(value) and np.isfinite(value) and value > 0):
            raise InvalidFlow(f"{name}.depth must be a finite number > 0 m, got {value!r}")
        out.append(DepthPoint(float(position[0]), float(position[1]), float(value)))
    return tuple(out)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
