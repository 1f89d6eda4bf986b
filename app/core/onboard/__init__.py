"""On-board reference: what drifter firmware ports.

Standard library only (``struct``, ``zlib``, ``math``, ``array``, ``hashlib``): the v1 policy
file decoder with every check, conservative bilinear lookups, the UTM projection of GPS fixes,
the drift/actuate hybrid automaton (paper Fig. 5) and policy selection by time of day. The
conformance tests in ``tests/core/test_onboard.py`` pin its behaviour to the numpy codec.
"""

from app.core.onboard.controller import DEFAULT_HOLD_S, MAX_HOLD_S, Bearing, Controller, Mode
from app.core.onboard.format import GridRef, PolicyMeta, Validity, policy_id
from app.core.onboard.policy import OnboardPolicy
from app.core.onboard.selection import (
    clock_kind,
    clock_value,
    seconds_of_day,
    select_at,
    select_policy,
)
from app.core.onboard.utm import grid_to_true_bearing, meridian_convergence, utm_forward

__all__ = [
    "DEFAULT_HOLD_S",
    "MAX_HOLD_S",
    "Bearing",
    "Controller",
    "GridRef",
    "Mode",
    "OnboardPolicy",
    "PolicyMeta",
    "Validity",
    "clock_kind",
    "clock_value",
    "grid_to_true_bearing",
    "meridian_convergence",
    "policy_id",
    "seconds_of_day",
    "select_at",
    "select_policy",
    "utm_forward",
]
