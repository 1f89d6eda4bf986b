"""The drifter emulator: a fleet of software drifters that talks to driftnav only over REST.

Each emulated drifter registers, syncs its manifest and policy files with its own device
secret, runs the on-board reference controller in the mission's current (rebuilt from the
API's mission JSON) and reports its fixes as DN1 lines, buffering and resending whenever the
server is unreachable. ``driftnav emulate`` runs it; :func:`emulate` is the same from Python.
It imports the numeric core and the DN1 encoder, never the service's API, database or
services layers.
"""

from app.emulator.errors import EmulatorError
from app.emulator.run import (
    DrifterOutcome,
    EmulatorOptions,
    EmulatorReport,
    emulate,
    emulate_async,
    latest_start,
)

__all__ = [
    "DrifterOutcome",
    "EmulatorError",
    "EmulatorOptions",
    "EmulatorReport",
    "emulate",
    "emulate_async",
    "latest_start",
]
