"""What the service layer refuses, beyond the core's input errors."""

__all__ = ["Busy", "Conflict", "Forbidden", "NotFound"]


class NotFound(Exception):
    """An id or name in the request does not exist."""


class Conflict(Exception):
    """The request contradicts stored state (a duplicate name, a region still in use)."""


class Forbidden(Exception):
    """The caller is known but may not touch this object (another drifter's data)."""


class Busy(Exception):
    """The process is running as much of this kind of work as it takes; retry shortly (429)."""
