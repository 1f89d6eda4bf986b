"""Missions shipped with driftnav, as plain data (GeoJSON in lon/lat plus parameters)."""

from app.core.scenarios.base import Scenario
from app.core.scenarios.bend import OXBOW
from app.core.scenarios.demo import DEMO

__all__ = ["DEMO", "OXBOW", "SCENARIOS", "Scenario", "get_scenario"]

SCENARIOS = {s.name: s for s in (DEMO, OXBOW)}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``; a ``KeyError`` lists the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; known: {sorted(SCENARIOS)}") from None
