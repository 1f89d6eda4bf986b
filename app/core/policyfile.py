"""Policy file v1, numpy side: the in-memory policy and its binary encoding.

The byte layout and every container check live in :mod:`app.core.onboard.format` (plain
standard library, shared with the on-board decoder); this module turns arrays into codes and
back. Quantization is conservative in the direction the controller needs:

- ``V_shore`` rounds *down* to a tenth of a second (a drifter is never told it has more time
  before the bank than it has); above 6553.4 s it saturates at 6553.4 s, still a lower bound.
- ``V_center`` rounds *up* (the centre is never closer than reported); above 6553.4 s it is
  stored as ∞, still an upper bound. Only times up to a few hundred seconds matter on board.
- Headings are int8 pairs ``≈ 127·h``, ``(−128, −128)`` where undefined, decoded renormalized.
  The encoder picks, by angle, the nearest of the 928 pairs ``q`` with ``round(127·q/|q|) = q``
  (angle error ≤ 0.32°), so decoding and re-encoding gives the same bytes (and the same id).
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass

import numpy as np

from app.core.errors import InvalidArray, InvalidInput
from app.core.onboard.format import (
    HEADING_SCALE,
    HEADING_UNDEFINED,
    TIME_INF,
    TIME_MAX_CODE,
    TIME_SCALE,
    GridRef,
    PolicyMeta,
    Validity,
    build,
    parse,
    policy_id,
)

__all__ = ["GridRef", "PolicyData", "PolicyMeta", "Validity", "decode", "encode", "policy_id"]

_MAX_TIME_S = TIME_MAX_CODE / TIME_SCALE
_UNIT_TOLERANCE = 1e-6


@dataclass(frozen=True, eq=False)
class PolicyData:
    """A policy as the assembly step produces it and the codec stores it.

    Arrays are copied, made read-only and indexed ``[row, col] = [y, x]``, row 0 south,
    cell ``[j, i]`` centred at ``(x0 + i·dx, y0 + j·dy)`` of ``meta.grid``.

    Attributes
    ----------
    meta : PolicyMeta
        Georeference, thresholds, speeds, validity, names, creation time.
    V_shore : ndarray of float64, shape (ny, nx)
        Time until the worst-case push reaches the bank, seconds, ``≥ 0``; ``inf`` = never.
    V_center : ndarray of float64, shape (ny, nx)
        Minimum time to reach the mid-channel target at speed ā − b̄, seconds, ``≥ 0``;
        ``inf`` = unreachable.
    hx, hy : ndarray of float64, shape (ny, nx)
        Optimal heading L*(x), unit vector (east, north); NaN in both where undefined.
    safe : ndarray of bool, shape (ny, nx)
        Safe set C (the complement of ``T_shore``), used for ``L = {V_center ≤ 8 s} ∩ C``.
    """

    meta: PolicyMeta
    V_shore: np.ndarray
    V_center: np.ndarray
    hx: np.ndarray
    hy: np.ndarray
    safe: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.meta, PolicyMeta):
            raise InvalidInput(f"meta must be a PolicyMeta, got {type(self.meta).__name__}")
        shape = (self.meta.grid.ny, self.meta.grid.nx)
        arrays = {}
        for name in ("V_shore", "V_center", "hx", "hy"):
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != shape:
                raise InvalidArray(f"{name} has shape {a.shape}, the grid is (ny, nx) = {shape}")
            arrays[name] = a
        for name in ("V_shore", "V_center"):
            if not np.all(arrays[name] >= 0):  # also false for NaN
                raise InvalidArray(f"{name} must be ≥ 0 seconds (inf allowed), without NaN")
        hx, hy = arrays["hx"], arrays["hy"]
        undefined = np.isnan(hx)
        if np.any(undefined != np.isnan(hy)):
            raise InvalidArray("hx and hy must be NaN in the same cells (undefined heading)")
        with np.errstate(invalid="ignore"):
            off_unit = np.abs(np.hypot(hx, hy) - 1) > _UNIT_TOLERANCE
        if np.any(off_unit & ~undefined):
            raise InvalidArray(f"headings must be unit vectors (±{_UNIT_TOLERANCE}) or NaN")
        safe = np.array(self.safe)
        if safe.dtype != np.bool_ or safe.shape != shape:
            raise InvalidArray(
                f"safe must be a bool array of shape {shape}, got {safe.dtype} {safe.shape}"
            )
        arrays["safe"] = safe
        for name, a in arrays.items():
            a.flags.writeable = False
            object.__setattr__(self, name, a)


def encode(policy: PolicyData, *, compress: bool = True) -> bytes:
    """Serialize a policy to format v1.

    Parameters
    ----------
    policy : PolicyData
    compress : bool
        Row-delta + zlib on every section (default). ``False`` stores raw payloads, about
        6 bytes per cell, for readers that want random access to a mapped file.

    Returns
    -------
    bytes
        The file; its id is :func:`policy_id` of these bytes.
    """
    if not isinstance(policy, PolicyData):
        raise InvalidInput(f"policy must be a PolicyData, got {type(policy).__name__}")
    shore = _time_codes(policy.V_shore, round_up=False)
    center = _time_codes(policy.V_center, round_up=True)
    heading = _heading_codes(policy.hx, policy.hy)
    safe = np.packbits(policy.safe.ravel(), bitorder="little")
    return build(
        policy.meta,
        array("H", shore.tobytes()),
        array("H", center.tobytes()),
        heading.tobytes(),
        safe.tobytes(),
        compress=compress,
    )


def decode(data: bytes) -> PolicyData:
    """Parse and check a v1 file (raises ``PolicyFormatError``), returning float arrays.

    Times are ``code / 10`` seconds (``inf`` for ``0xFFFF``); headings are the stored int8
    pairs divided by their norm, NaN where undefined.
    """
    parsed = parse(data)
    shape = (parsed.meta.grid.ny, parsed.meta.grid.nx)
    pairs = np.frombuffer(parsed.heading, dtype=np.int8).reshape(*shape, 2).astype(np.float64)
    undefined = pairs[..., 0] == HEADING_UNDEFINED
    norm = np.sqrt(pairs[..., 0] ** 2 + pairs[..., 1] ** 2)
    safe = np.unpackbits(
        np.frombuffer(parsed.safe, dtype=np.uint8), count=shape[0] * shape[1], bitorder="little"
    )
    return PolicyData(
        meta=parsed.meta,
        V_shore=_times(parsed.v_shore, shape),
        V_center=_times(parsed.v_center, shape),
        hx=np.where(undefined, np.nan, pairs[..., 0] / norm),
        hy=np.where(undefined, np.nan, pairs[..., 1] / norm),
        safe=safe.astype(bool).reshape(shape),
    )


def _time_codes(V: np.ndarray, *, round_up: bool) -> np.ndarray:
    """uint16 tenths of a second: the nearest code below (``round_up=False``) or above.

    ``floor``/``ceil`` of ``10·V`` can be off by one where ``10·V`` rounds across an integer,
    so each code is nudged until ``code / 10`` (the decoder's exact float) brackets ``V``.
    """
    finite = np.isfinite(V)
    v = np.where(finite, np.minimum(V, _MAX_TIME_S), 0.0)
    if round_up:
        c = np.ceil(v * TIME_SCALE)
        c = np.where(c / TIME_SCALE < v, c + 1, c)
        c = np.where((c > 0) & ((c - 1) / TIME_SCALE >= v), c - 1, c)
        stored = finite & (V <= _MAX_TIME_S)
    else:
        c = np.floor(v * TIME_SCALE)
        c = np.where(c / TIME_SCALE > v, c - 1, c)
        c = np.where((c + 1) / TIME_SCALE <= v, c + 1, c)
        stored = finite
    return np.where(stored, c, TIME_INF).astype(np.uint16)


def _times(codes: array, shape: tuple[int, int]) -> np.ndarray:
    c = np.frombuffer(codes, dtype=np.uint16).reshape(shape)
    return np.where(c == TIME_INF, np.inf, c / TIME_SCALE)


def _stable_heading_pairs() -> tuple[np.ndarray, np.ndarray]:
    """int8 pairs that survive decode (normalize) + encode (``round(127·h)``), by angle."""
    east, north = (c.ravel() for c in np.meshgrid(np.arange(-127, 128), np.arange(-127, 128)))
    pairs = np.stack([east, north], axis=-1)
    norm = np.hypot(east, north)
    pairs, norm = pairs[norm > 0], norm[norm > 0]
    stable = np.all(np.rint(HEADING_SCALE * pairs / norm[:, None]) == pairs, axis=1)
    pairs = pairs[stable]
    angles = np.arctan2(pairs[:, 1], pairs[:, 0])
    order = np.argsort(angles)
    return angles[order], pairs[order].astype(np.int8)


_PAIR_ANGLES, _PAIRS = _stable_heading_pairs()


def _heading_codes(hx: np.ndarray, hy: np.ndarray) -> np.ndarray:
    """int8 ``(east, north)`` pairs, shape ``(ny, nx, 2)``: the stable pair nearest in angle."""
    defined = ~np.isnan(hx)
    angle = np.arctan2(np.where(defined, hy, 0.0), np.where(defined, hx, 1.0))
    above = np.searchsorted(_PAIR_ANGLES, angle) % len(_PAIRS)
    below = (above - 1) % len(_PAIRS)
    gap = [np.abs((angle - _PAIR_ANGLES[k] + np.pi) % (2 * np.pi) - np.pi) for k in (below, above)]
    codes = _PAIRS[np.where(gap[0] <= gap[1], below, above)]
    codes[~defined] = HEADING_UNDEFINED
    return codes
