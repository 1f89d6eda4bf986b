"""Operator tokens: random secrets handed out once, stored as SHA-256."""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
import unicodedata

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.errors import InvalidInput
from app.db.models import ROLES, ApiToken, Drifter, utcnow
from app.services.errors import NotFound

__all__ = [
    "SIGNATURE_WINDOW_S",
    "add_token",
    "check_signature",
    "create_token",
    "drifter_by_name",
    "drifter_by_secret",
    "hash_token",
    "issue_device_token",
    "list_tokens",
    "operator_by_secret",
    "revoke_token",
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


def add_token(*, session: Session, name: str, role: str) -> tuple[ApiToken, str]:
    """:func:`create_token`, committed."""
    row, secret = create_token(session, name, role)
    session.commit()
    return row, secret


def list_tokens(*, session: Session) -> list[ApiToken]:
    return list(session.scalars(select(ApiToken).order_by(ApiToken.id)))


def revoke_token(*, session: Session, token_id: int) -> None:
    """Revoke a token (again is a no-op, keeping the first revocation's time)."""
    token = session.get(ApiToken, token_id)
    if token is None:
        raise NotFound(f"no token with id {token_id}")
    token.revoked_at = token.revoked_at or utcnow()
    session.commit()


def operator_by_secret(*, session: Session, secret: str) -> ApiToken | None:
    """The unrevoked operator token whose secret is ``secret``, or None."""
    return session.scalar(
        select(ApiToken).where(
            ApiToken.token_hash == hash_token(secret), ApiToken.revoked_at.is_(None)
        )
    )


# -- drifter (device) secrets -----------------------------------------------------------

SIGNATURE_WINDOW_S = 300
"""How far a signed request's timestamp may be from the server's clock, s."""

DEVICE_PREFIX = "dd_"
_UNIX_SECONDS = re.compile(r"[0-9]{1,12}", re.ASCII)


def drifter_by_secret(*, session: Session, secret: str) -> Drifter | None:
    """The drifter whose current device secret is ``secret``, or None."""
    return session.scalar(select(Drifter).where(Drifter.token_hash == hash_token(secret)))


def drifter_by_name(*, session: Session, name: str) -> Drifter | None:
    """The drifter named ``name``, or None (also for a name that is not printable: NUL,
    which PostgreSQL text cannot hold, never reaches a query)."""
    if not name.isprintable():
        return None
    return session.scalar(select(Drifter).where(Drifter.name == name))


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
