"""Operator tokens: random secrets handed out once, stored as SHA-256."""

from __future__ import annotations

import hashlib
import secrets

from sqlalchemy.orm import Session

from app.db.models import ROLES, ApiToken, utcnow

__all__ = ["create_token", "hash_token"]

PREFIX = "dn_"


def hash_token(token: str) -> str:
    """Tokens are 256-bit random strings, so one SHA-256 suffices to store them safely."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_token(session: Session, name: str, role: str) -> tuple[ApiToken, str]:
    """A new token row (added to ``session``) and its secret, which is not stored."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    secret = PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(name=name, role=role, token_hash=hash_token(secret), created_at=utcnow())
    session.add(row)
    session.flush()
    return row, secret
