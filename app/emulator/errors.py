"""The emulator's one error: what stops a run, said so an operator can act on it."""

__all__ = ["EmulatorError"]


class EmulatorError(RuntimeError):
    """The run cannot go on: the mission is unusable for emulation, the server refused a
    request it must grant (bad token, unknown mission), or it stayed unreachable too long."""
