"""A mission's encoded policy files, one per path choice, for its first window (the simulator
tests: tests/core/test_simulate.py, tests/core/test_simulate_tide.py)."""

import datetime as dt

from app.core.policy import build_policy

NOW = dt.datetime(2026, 12, 12, tzinfo=dt.UTC)


def files(mission):
    window = mission.windows[0]
    return {
        name: build_policy(mission, window, choice, created=NOW).encode()
        for name, choice in mission.path_choices.items()
    }
