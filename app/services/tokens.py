"""Operator tokens: random secrets handed out once, stored as SHA-256."""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
import unicodedata

from sqlalchemy.orm import Session

from app.core.errors import InvalidInput
from app.db.models import ROLES, ApiToken, utcnow

__all__ = [
    "SIGNATURE_WINDOW_S",
    "check_signature",
    "create_token",
    "hash_token",
    "issue_device_token",
    "signature",
]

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


# -- drifter (device) secrets -----------------------------------------------------------

SIGNATURE_WINDOW_S = 300
"""How far a signed request's timestamp may be from the server's clock, s."""

DEVICE_PREFIX = "dd_"
_UNIX_SECONDS = re.compile(r"[0-9]{1,12}", re.ASCII)


def issue_device_token(drifter) -> str:
    """A new device secret for ``drifter`` (replacing any older one); only its hash is kept."""
    secret = DEVICE_PREFIX + secrets.token_urlsafe(32)
    drifter.token_hash = hash_token(secret)
    drifter.token_created_at = utcnow()
    return secret


def signature(token_hash: str, timestamp: str, method: str, target: str, body: bytes) -> str:
    """HMAC-SHA256 request signature, hex. The key is the SHA-256 (hex) of the device secret,
    which the device derives and the server stores; the message binds time, method, target
    (path, and ``?query`` when there is one, as sent) and body, so a captured request cannot
    be replayed outside the time window or altered (its ``?mode=`` included)."""
    message = "\n".join((timestamp, method.upper(), target, hashlib.sha256(body).hexdigest()))
    return hmac.new(token_hash.encode(), message.encode(), hashlib.sha256).hexdigest()


def check_signature(
    token_hash: str, timestamp: str, signed: str, method: str, target: str, body: bytes, now
) -> str | None:
    """The reason a signed request is refused, or None when it is genuine and fresh."""
    if not _UNIX_SECONDS.fullmatch(timestamp):
        return "X-Driftnav-Timestamp must be unix seconds"
    if abs(now.timestamp() - int(timestamp)) > SIGNATURE_WINDOW_S:
        return f"request timestamp is more than {SIGNATURE_WINDOW_S} s from the server's clock"
    expected = signature(token_hash, timestamp, method, target, body)
    given = signed.strip().lower()
    # compare_digest refuses non-ASCII text (a TypeError, so a 500) rather than comparing it.
    if not given.isascii() or not hmac.compare_digest(expected, given):
        return "request signature does not match"
    return None
