"""One solve, as a worker runs it: spec in, policy file and map artifacts out.

Runs in a worker process (embedded pool or Dask worker) with nothing but the spec and the
flow files' bytes: no database, no data directory. The dispatcher stores what it returns.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from typing import Any

import numpy as np

from app.core.geometry import rasterize
from app.core.policy import HORIZON_FACTOR, build_policy
from app.core.preview import (
    encode_png,
    image_bounds,
    image_corners,
    render_heading,
    render_speed,
    render_time,
)
from app.core.spec import build_mission

__all__ = ["PREVIEW_LAYERS", "run_solve"]

PREVIEW_LAYERS = ("v_shore", "v_center", "heading", "flow")


def run_solve(
    spec: Mapping[str, Any],
    flow_files: Mapping[str, bytes],
    report: Callable[[float], None] | None = None,
) -> dict[str, Any]:
    """Build the policy of ``spec`` (``mission``, ``choice``, ``window``, ``method``,
    ``max_cells``) and everything the planner shows about it.

    Returns a plain dict (picklable for any executor): ``policy`` (v1 file bytes),
    ``contours`` (GeoJSON), ``previews`` (layer → PNG bytes), ``preview`` (bounds, corners,
    colour scale), ``feasibility`` (the report, with the safety certificate) and ``timings``.
    """
    mission = build_mission(
        spec["mission"],
        [spec["choice"]],
        [spec["window"]],
        flow_files=flow_files,
        max_cells=spec.get("max_cells"),
    )
    window = mission.windows[0]
    choice = mission.path_choices[spec["choice"]["name"]]
    policy = build_policy(
        mission, window, choice, created=datetime.now(UTC), method=spec["method"], progress=report
    )
    data = policy.data
    horizon = HORIZON_FACTOR * mission.shore_s
    water = rasterize(mission.geometry.water, mission.grid)
    speed = np.hypot(window.u, window.v)
    flow_max = float(speed[water].max()) if water.any() else 0.0
    previews = {
        "v_shore": render_time(data.V_shore, horizon),
        "v_center": render_time(data.V_center, horizon),
        "heading": render_heading(data.hx, data.hy),
        "flow": render_speed(window.u, window.v, water, vmax=flow_max or None),
    }
    return {
        "policy": policy.encode(),
        "contours": policy.contours(),
        "previews": {name: encode_png(rgba) for name, rgba in previews.items()},
        "preview": {
            "bounds": image_bounds(mission.grid),
            "corners": image_corners(mission.grid),
            "scales": {
                "v_shore": [0.0, horizon, "s"],
                "v_center": [0.0, horizon, "s"],
                "heading": [0.0, 360.0, "deg"],
                "flow": [0.0, flow_max, "m/s"],
            },
        },
        "feasibility": policy.report(),
        "timings": policy.timings,
    }
