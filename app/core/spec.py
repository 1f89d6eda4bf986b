"""A mission as plain JSON data, and the inputs of one solve, hashed so results can be reused.

The web layer stores missions as rows and GeoJSON; the job layer ships one solve to a worker
process or a Dask worker. Both speak this JSON form, and :func:`build_mission` turns it into the
:class:`~app.core.mission.Mission` the policy build takes. Shape (SI units, lon/lat GeoJSON)::

    mission = {
        "name": "demo", "water": <GeoJSON>, "reach": <GeoJSON polygon or None>,
        "regions": <FeatureCollection>, "resolution_m": 4.0, "padding_m": 0.0,
        "a_max": 0.45, "b_max": 0.1, "a_push": 0.1, "center_s": 8.0, "shore_s": 300.0,
        "model_error": 0.0,   # optional, m/s: bound of |true current − modelled current|
        "tidal_epoch": "2026-12-01T00:00:00Z",  # optional: UTC instant of tidal phase 0°
    }
    choice = {"name": "main", "shore": ["R1", "R4"], "center": ["R6", "R3"]}
    window = {
        "name": "ebb", "validity": {"kind": "time_of_day", "start": 0.0, "end": 28800.0},
        "flow": {"kind": "synthetic", "discharge": 360.0, "tidal_amplitude": 120.0,
                 "phase": 0.0, "depth": 4.0,   # phase: degrees of the M2 cycle, [0, 360)
                 "banks": [{"position": [lon, lat], "fraction": 0.0}, ...],
                 "depth_model": {"kind": "channel", "bank_depth": 1.0, "bend_shift": 1.0}
                             or {"kind": "points", "points": [{"position": [lon, lat],
                                                               "depth": 3.2}, ...]}?}
             or {"kind": "file", "format": "csv" | "netcdf", "sha256": <hex>, "time": <ISO>?,
                 "filename": <as uploaded>?},
    }

A synthetic flow without ``depth_model`` has the uniform depth ``depth`` (potential flow); with
a ``channel`` one, ``depth`` is the thalweg's and the banks' is ``bank_depth``
(:class:`~app.core.flow.ChannelDepth`); with ``points``, the depth is interpolated from measured
points (:func:`~app.core.flow.depth_from_points`) and ``depth`` is not used. A spec without the
key means, and hashes, what it did before the key existed.

``reach`` is the modelled rectangle whose edges are the open ends of the channel; without one
it is the water outline's bounding box. Flow files travel as bytes keyed by their SHA-256.

``tidal_epoch`` (absent: :data:`~app.core.flow.tide.EPOCH_ZERO`) is the mission's harmonic
reference, the instant of phase 0° of its M2 tide (:func:`~app.core.flow.tide.tidal_phase`):
it says when a ``tidal_phase`` window is in force, not what its policy is, so
:func:`inputs_hash` leaves it out and changing it re-solves nothing.
"""

from __future__ import annotations

import hashlib
import json
import re
import tempfile
import unicodedata
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.core.errors import InvalidFlow, InvalidInput
from app.core.flow import ChannelDepth, TidalDischarge, read_csv_flow, read_netcdf_flow
from app.core.flow.tide import EPOCH_ZERO, parse_epoch
from app.core.geometry import MissionGeometry, PathChoice, parse_outline, project, rasterize
from app.core.grid import Grid
from app.core.mission import (
    BankPoint,
    DepthPoint,
    Mission,
    TidalWindow,
    WindowTide,
    reach_cells,
    synthetic_flow,
)
from app.core.onboard.format import NAME_BYTES, VERSION, Validity, check_speeds

__all__ = [
    "FLOW_FORMATS",
    "SPEC_VERSION",
    "build_mission",
    "check_model_error",
    "check_name",
    "check_path_name",
    "depth_model",
    "inputs_hash",
    "mission_grid",
    "read_flow_file",
    "scenario_spec",
]

SPEC_VERSION = 4
"""Bumped whenever the meaning of a spec or the solver's output for it changes, so stored
policies built by older code are not reused. 2: certified ``V_shore`` (margin from measured
error, repair), horizon ``2·shore_s``, the feasibility report's entry cells and places.
3: the ``V_shore`` margin counts cells crossed at the local speed. 4: ``V_center`` is solved to
the part of ``T_center`` clear of the danger threshold (``V_shore > shore_s``)."""

FLOW_FORMATS = ("csv", "netcdf")


_UNADDRESSABLE_CATEGORIES = {
    "Cc": "a control character",
    "Cf": "an invisible formatting character",
    "Cs": "a surrogate",
    "Co": "a private-use character",
    "Cn": "an unassigned character",
    "Zl": "a line separator",
    "Zp": "a paragraph separator",
}


def check_path_name(value: str, what: str = "a name") -> str:
    """The name rule for everything a URL path addresses by name (path choices, tidal
    windows): ``value`` in Unicode NFC, or InvalidInput saying why it cannot be addressed.

    A name must not be ``.`` or ``..`` or hold ``/`` or ``\\`` (clients normalise such paths:
    ``DELETE …/path-choices/..`` went out as ``DELETE …/missions/2``), nor start or end with
    a space, nor hold control, invisible-formatting (zero-width), separator, private-use or
    unassigned characters (U+0085, U+200B look like nothing, or like another name).
    """
    name = unicodedata.normalize("NFC", value)
    if name in (".", ".."):
        raise InvalidInput(f"{what} cannot be {name!r}: a URL path cannot address it")
    if "/" in name or "\\" in name:
        raise InvalidInput(f"{what} cannot hold '/' or '\\' (it names one URL segment)")
    for char in name:
        kind = _UNADDRESSABLE_CATEGORIES.get(unicodedata.category(char))
        if kind is not None:
            raise InvalidInput(f"{what} cannot hold {kind} (U+{ord(char):04X})")
    if name != name.strip():
        raise InvalidInput(f"{what} cannot start or end with a space")
    return name


def check_name(value: Any, what: str) -> str:
    """A mission, window or path-choice name that fits the policy file header."""
    limit = NAME_BYTES[what]
    if not isinstance(value, str) or not value.strip() or "\0" in value:
        raise InvalidInput(f"{what} name must be a non-empty string without NUL, got {value!r}")
    if len(value.encode("utf-8")) > limit:
        raise InvalidInput(f"{what} name {value!r} is longer than {limit} bytes in UTF-8")
    return value


def inputs_hash(
    mission: Mapping[str, Any],
    choice: Mapping[str, Any],
    window: Mapping[str, Any],
    method: str,
) -> str:
    """SHA-256 (hex) of everything that determines a policy except its creation time.

    Canonical JSON (sorted keys, no whitespace, no NaN), the spec version and the policy
    file version, so the same inputs always hash alike and a format change invalidates reuse.
    """
    document = {
        "spec": SPEC_VERSION,
        "format": VERSION,
        "method": method,
        "mission": {k: v for k, v in mission.items() if k != "tidal_epoch"},
        "choice": choice,
        "window": window,
    }
    text = json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _reach_bounds(
    mission: Mapping[str, Any], geometry: MissionGeometry
) -> tuple[float, float, float, float]:
    reach = mission.get("reach")
    if reach is None:
        return geometry.water.bounds
    return project(parse_outline(reach, name="modelled reach"), geometry.epsg).bounds


def mission_grid(
    mission: Mapping[str, Any], *, max_cells: int | None = None
) -> tuple[MissionGeometry, tuple[float, float, float, float], Grid]:
    """Parsed geometry, modelled rectangle (metres) and grid of a mission spec.

    Raises the geometry and grid errors (:class:`~app.core.errors.GridTooLarge` names the
    coarsest resolution that would fit ``max_cells``), and :class:`InvalidInput` for
    unusable speeds or thresholds.
    """
    check_name(mission.get("name"), "mission")
    a_max, b_max, _ = check_speeds(
        mission.get("a_max"), mission.get("b_max"), mission.get("a_push")
    )
    check_model_error(mission.get("model_error", 0.0), a_max, b_max)
    parse_epoch(mission.get("tidal_epoch", EPOCH_ZERO))
    for key in ("center_s", "shore_s"):
        value = mission.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
            raise InvalidInput(f"{key} must be a positive number of seconds, got {value!r}")
    geometry = MissionGeometry.from_geojson(mission["water"], mission.get("regions"))
    reach = _reach_bounds(mission, geometry)
    grid = Grid.covering(
        reach,
        mission["resolution_m"],
        mission.get("padding_m", 0.0),
        geometry.epsg,
        max_cells=max_cells,
    )
    return geometry, reach, grid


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


def _window(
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


def build_mission(
    mission: Mapping[str, Any],
    choices: Sequence[Mapping[str, Any]],
    windows: Sequence[Mapping[str, Any]],
    *,
    flow_files: Mapping[str, bytes] | None = None,
    max_cells: int | None = None,
) -> Mission:
    """The :class:`Mission` of a spec with the given path choices and tidal windows.

    A solve passes one choice and one window; the flow of every window given is computed.
    """
    geometry, reach, grid = mission_grid(mission, max_cells=max_cells)
    path_choices = {}
    for c in choices:
        name = check_name(c.get("name"), "path_choice")
        path_choices[name] = PathChoice(name, tuple(c["shore"]), tuple(c["center"]))
        geometry.targets(path_choices[name], grid)  # names unknown regions, empty targets
    unit_flows: dict[str, Any] = {}
    return Mission(
        name=mission["name"],
        geometry=geometry,
        reach=reach,
        grid=grid,
        path_choices=path_choices,
        windows=[_window(w, geometry, grid, reach, flow_files or {}, unit_flows) for w in windows],
        a_max=float(mission["a_max"]),
        b_max=float(mission["b_max"]),
        a_push=float(mission["a_push"]),
        center_s=float(mission["center_s"]),
        shore_s=float(mission["shore_s"]),
        model_error=float(mission.get("model_error", 0.0)),
        tidal_epoch=parse_epoch(mission.get("tidal_epoch", EPOCH_ZERO)),
    )


def check_model_error(model_error: Any, a_max: float, b_max: float) -> float:
    """The model error bound (m/s), checked: finite, ``≥ 0``, and small enough that the
    drifter still outruns wind plus model error (``b̄ + δ < ā``)."""
    if isinstance(model_error, bool) or not isinstance(model_error, int | float):
        raise InvalidInput(f"model_error must be a speed in m/s, got {model_error!r}")
    if not (np.isfinite(model_error) and model_error >= 0.0):
        raise InvalidInput(f"model_error must be a finite speed ≥ 0 m/s, got {model_error!r}")
    if not b_max + model_error < a_max:
        raise InvalidInput(
            f"b_max + model_error ({b_max} + {model_error} m/s) must be below a_max ({a_max} "
            "m/s): the drifter must outrun the wind and the model's error to reach the centre"
        )
    return float(model_error)


def scenario_spec(scenario: Any) -> dict[str, Any]:
    """A shipped :class:`~app.core.scenarios.Scenario` as ``{"mission", "choices",
    "windows"}`` specs: how the service seeds the demo, and what ``Mission.from_scenario``
    builds from."""
    flow = scenario.flow
    return {
        "mission": {
            "name": scenario.name,
            "water": scenario.water,
            "reach": scenario.reach,
            "regions": scenario.regions,
            "resolution_m": scenario.resolution,
            "padding_m": 0.0,
            "a_max": scenario.a_max,
            "b_max": scenario.b_max,
            "a_push": scenario.a_push,
            "model_error": scenario.model_error,
            "center_s": scenario.center_threshold,
            "shore_s": scenario.shore_threshold,
            "tidal_epoch": scenario.tidal_epoch,
        },
        "choices": [
            {"name": name, "shore": list(c["shore"]), "center": list(c["center"])}
            for name, c in scenario.path_choices.items()
        ],
        "windows": [
            {
                "name": w["name"],
                "validity": w.get("validity")
                or {"kind": "time_of_day", "start": w["start_s"], "end": w["end_s"]},
                "flow": {
                    "kind": "synthetic",
                    "discharge": flow["discharge"],
                    "tidal_amplitude": flow["tidal_amplitude"],
                    "phase": w["phase"],
                    "depth": flow["depth"],
                    "banks": flow["banks"],
                },
            }
            for w in scenario.tidal_windows
        ],
    }
