"""Fixtures shared by the core tests."""

import pytest

from app.core.mission import Mission
from tests.support.missions import channel_scenario


@pytest.fixture(scope="session")
def channel():
    """The straight test channel of ``missions.channel_scenario``, on its 4 m grid."""
    return Mission.from_scenario(channel_scenario())
