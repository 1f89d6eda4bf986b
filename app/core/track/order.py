"""The canonical order of a drifter's fixes, from which every derived quantity is computed.

Fixes reach the server out of order and some twice (a batch resent after a GSM drop). Each
entry point of :mod:`app.core.track` first reduces its input to the *set* of fixes, sorted by
``(t, seq)``, so a late batch gives the same segments, velocities and events as a timely one.
"""

from __future__ import annotations

from collections.abc import Iterable
from datetime import UTC, datetime, timedelta

import numpy as np

from app.core.errors import InvalidInput
from app.core.fixes import EARLIEST, Fix, check_fix

__all__ = ["canonical_fixes", "epoch_us", "fix_key"]

_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)
_MICROSECOND = timedelta(microseconds=1)


def fix_key(fix: Fix) -> tuple[datetime, int]:
    """Sort key of a fix: ``(t, seq)``, a fix without ``seq`` before any with one at ``t``."""
    return fix.t, -1 if fix.seq is None else fix.seq


def canonical_fixes(fixes: Iterable[Fix]) -> list[Fix]:
    """The set of ``fixes``, checked, one per ``(t, seq)``, in ``(t, seq)`` order.

    Indices reported by the rest of :mod:`app.core.track` (``first_index``, ``fix_index``)
    refer to this list.

    Parameters
    ----------
    fixes : iterable of Fix
        In any order, possibly with repeats.

    Returns
    -------
    list of Fix
        Normalised by :func:`~app.core.fixes.check_fix` (UTC times, float coordinates). Two
        fixes with the same ``(t, seq)`` but different content are one fix to the store;
        the one kept is the smallest by its content, so the choice does not depend on order.

    Raises
    ------
    InvalidInput
        An item is not a :class:`~app.core.fixes.Fix` or fails ``check_fix`` (bad coordinates,
        naive or pre-2010 time, unknown mode, malformed seq or hash); the message names its
        position. Future times are not refused here: that is the ingest's judgement.
    """
    unique: dict[tuple[datetime, int], Fix] = {}
    for k, fix in enumerate(fixes):
        fix = _checked(fix, k)
        key = fix_key(fix)
        kept = unique.get(key)
        if kept is None or _content(fix) < _content(kept):
            unique[key] = fix
    return [unique[key] for key in sorted(unique)]


def epoch_us(fixes: list[Fix]) -> np.ndarray:
    """Fix times as integer microseconds since 1970-01-01T00:00Z, shape (n,), int64 (exact)."""
    return np.array([(f.t - _EPOCH) // _MICROSECOND for f in fixes], dtype=np.int64)


def _checked(fix: object, k: int) -> Fix:
    if not isinstance(fix, Fix):
        raise InvalidInput(f"fixes[{k}] is a {type(fix).__name__}, not a Fix")
    aware = isinstance(fix.t, datetime) and fix.t.utcoffset() is not None
    # ``now`` only bounds future times, which stored fixes may legitimately exceed later.
    result = check_fix(fix, fix.t if aware else EARLIEST)
    if isinstance(result, str):
        raise InvalidInput(f"fixes[{k}] is not a usable fix: {result}")
    return result


def _content(fix: Fix) -> tuple:
    optional = (fix.policy_sha, fix.battery_v, fix.hdop, fix.sats)
    return (fix.lat, fix.lon, fix.mode, *((v is not None, v or 0) for v in optional))
