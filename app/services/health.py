"""What the liveness check asks of the database."""

from __future__ import annotations

from sqlalchemy import text
from sqlalchemy.orm import Session

__all__ = ["check_database"]


def check_database(*, session: Session) -> None:
    """Raises the database's error when it does not answer a trivial query."""
    session.execute(text("SELECT 1"))
