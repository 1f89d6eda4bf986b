"""Operator tokens: random secrets handed out once, stored as SHA-256."""

from __future__ import annotations

import hashlib
import secrets
import unicodedata

from sqlalchemy.orm import Session

from app.core.errors import InvalidInput
from app.db.models import ROLES, ApiToken, utcnow

__all__ = ["create_token", "hash_token"]

PREFIX = "dn_"
MAX_NAME_LENGTH = 64  # the api_tokens.name column


def hash_token(token: str) -> str:
    """Tokens are 256-bit random strings, so one SHA-256 suffices to store them safely."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def create_token(session: Session, name: str, role: str) -> tuple[ApiToken, str]:
    """A new token row (added to ``session``) and its secret, which is not stored.

    The name is shown in listings and in 403 messages, so it must be printable: control
    characters (NUL above all, which PostgreSQL text cannot hold) are refused.
    """
    if role not in ROLES:
        raise InvalidInput(f"role must be one of {ROLES}, got {role!r}")
    if not name.strip() or len(name) > MAX_NAME_LENGTH:
        raise InvalidInput(f"token name must be 1 to {MAX_NAME_LENGTH} characters, got {name!r}")
    if any(unicodedata.category(c) == "Cc" for c in name):
        raise InvalidInput(f"token name {name!r} contains control characters; use printable text")
    secret = PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(name=name, role=role, token_hash=hash_token(secret), created_at=utcnow())
    session.add(row)
    session.flush()
    return row, secret
