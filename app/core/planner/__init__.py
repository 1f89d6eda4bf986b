"""What the planner's map asks of a mission: flow arrows, a policy readout at a point, the
feasibility report's failing cells, and a fleet rollout as GeoJSON.

Pure numerics over :class:`~app.core.mission.Mission`, the decoded on-board policy and
:func:`~app.core.simulate.simulate_fleet`; the web layer only turns rows into these inputs.
Positions come in and go out as WGS84 lon/lat; vectors and bearings on the map are relative
to *true* north (the grid's axes differ by the meridian convergence, about a degree).

Two modules, all re-exported here: :mod:`~app.core.planner.maps` (flow arrows, point readout,
failing cells) and :mod:`~app.core.planner.fleet` (fleet rollouts, the margin, the current
through the tide, GeoJSON of a rollout).
"""

from app.core.planner.fleet import (
    OUTCOMES,
    check_launch,
    fleet_config,
    fleet_geojson,
    mission_margin,
    simulate_mission,
    through_tide_start,
    through_tide_summary,
    tide_current,
)
from app.core.planner.maps import (
    MAX_FAILING_POINTS,
    failing_cells,
    flow_arrows,
    grid_of,
    point_readout,
    water_cells,
)

__all__ = [
    "MAX_FAILING_POINTS",
    "OUTCOMES",
    "check_launch",
    "failing_cells",
    "fleet_config",
    "fleet_geojson",
    "flow_arrows",
    "grid_of",
    "mission_margin",
    "point_readout",
    "simulate_mission",
    "through_tide_start",
    "through_tide_summary",
    "tide_current",
    "water_cells",
]
