"""Derived data of a drifter's telemetry: mode segments, drift-only velocities, exports, events.

Pure functions of the *set* of a drifter's fixes: each entry point sorts its input by
``(t, seq)`` and drops repeats (:func:`canonical_fixes`), so a batch arriving late or twice
gives the same answer as one on time. Positions are WGS84 at the edges and UTM metres inside;
times are UTC; velocities m/s.
"""

from app.core.track.events import (
    DEFAULT_STALE_AFTER_S,
    EVENT_KINDS,
    Event,
    EventReplay,
    ReplayCheckpoint,
    ServedSha,
    detect_events,
    replay_events,
)
from app.core.track.export import (
    CSV_COLUMNS,
    MAX_DRIFTER_ID,
    trajectory_netcdf,
    velocities_csv,
    velocities_geojson,
)
from app.core.track.order import canonical_fixes, fix_key
from app.core.track.segments import ActuatedTime, Segment, actuated_fraction, mode_segments
from app.core.track.velocity import DEFAULT_MAX_GAP_S, DriftVelocities, drift_velocities

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_MAX_GAP_S",
    "DEFAULT_STALE_AFTER_S",
    "EVENT_KINDS",
    "MAX_DRIFTER_ID",
    "ActuatedTime",
    "DriftVelocities",
    "Event",
    "EventReplay",
    "ReplayCheckpoint",
    "Segment",
    "ServedSha",
    "actuated_fraction",
    "canonical_fixes",
    "detect_events",
    "drift_velocities",
    "fix_key",
    "mode_segments",
    "replay_events",
    "trajectory_netcdf",
    "velocities_csv",
    "velocities_geojson",
]
