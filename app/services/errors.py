"""What the service layer refuses, beyond the core's input errors."""

__all__ = ["Conflict", "Forbidden", "NotFound"]


class NotFound(Exception):
    """An id or name in the request does not exist."""


class Conflict(Exception):
    """The request contradicts stored state (a duplicate name, a region still in use)."""


class Forbidden(Exception):
    """The caller is known but may not touch this object (another drifter's data)."""
