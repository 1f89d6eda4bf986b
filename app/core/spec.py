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

The parsers live below the :class:`~app.core.mission.Mission` they build, so that
``Mission.from_scenario`` needs nothing from here: the mission fields in
:mod:`app.core.mission`, the windows in :mod:`app.core.window`, the names in
:mod:`app.core.checks`. This module re-exports them as the one place the other layers import a
spec's functions from.
"""

from __future__ import annotations

import hashlib
import json
import unicodedata
from collections.abc import Mapping
from typing import Any

from app.core.checks import check_name
from app.core.errors import InvalidInput
from app.core.mission import build_mission, check_model_error, mission_grid, scenario_spec
from app.core.onboard.format import VERSION
from app.core.window import (
    DEPTH_MODEL_KINDS,
    FLOW_FORMATS,
    MAX_DEPTH_POINTS,
    depth_model,
    read_flow_file,
)

__all__ = [
    "DEPTH_MODEL_KINDS",
    "FLOW_FORMATS",
    "MAX_DEPTH_POINTS",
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
