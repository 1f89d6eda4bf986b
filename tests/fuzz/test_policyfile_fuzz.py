"""Fuzzing the policy-file decoders (issue 7, item 1): ``PolicyFormatError`` or a valid policy.

Both readers of format v1 — the numpy codec (``app.core.policyfile.decode``) and the on-board
reference (``OnboardPolicy.decode``, what firmware ports) — are fed arbitrary bytes, a real
policy file (the 120 m channel of the core tests, solved and encoded, 101 × 251 cells) and small
synthetic files, mutated byte-wise. Every byte of a file is under a CRC32, so mutations alone
stop at the first check; most cases are therefore *resealed*: after the mutation the header and
section CRCs are recomputed from the layout in ``docs/policy-format.md`` (independently of the
decoder), so corrupted sizes, flags, tags, zlib streams, header fields and payload codes reach
the checks behind the CRCs. Files are also laid out here from arbitrary header fields and
payloads (right or wrong lengths, any flags, compressed or not).

The property (docs/policy-format.md, "Checks a reader makes"): a reader raises
``PolicyFormatError`` with a message, and nothing else; both readers accept the same files; an
accepted file has non-negative, NaN-free times, unit-or-undefined headings on its grid, and
re-encodes to the same times, safe set and headings (within the 0.32° quantization); its
on-board lookups are finite or ∞, never NaN. Hypothesis runs derandomized with bounded
examples, so CI is reproducible and the file takes seconds.
"""

from __future__ import annotations

import math
import re
import struct
import zlib
from datetime import UTC, datetime
from functools import cache

import numpy as np
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from app.core.errors import PolicyFormatError
from app.core.mission import Mission
from app.core.onboard import GridRef, OnboardPolicy, PolicyMeta, Validity
from app.core.policy import build_policy
from app.core.policyfile import PolicyData, decode, encode
from tests.support.missions import channel_scenario

CREATED = datetime(2026, 5, 17, 6, 30, tzinfo=UTC)
FUZZ = settings(
    max_examples=600,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

# The v1 layout as docs/policy-format.md gives it (not imported from the decoder).
HEADER = struct.Struct("<4sHHIHH11dqBBH32s32s64s")  # followed by its CRC32
SECTION = struct.Struct("<4sB3sII")  # tag, flags, reserved, raw length, stored length; CRC32
CRC = struct.Struct("<I")
TAGS = (b"VSHR", b"VCTR", b"HEAD", b"SAFE")


@cache
def channel_file() -> bytes:
    """The real thing: the channel mission's policy, solved and encoded (about 4 kB)."""
    mission = Mission.from_scenario(channel_scenario())
    choice = mission.path_choices["only"]
    return build_policy(mission, mission.windows[0], choice, created=CREATED).encode()


def small_policy(nx: int, ny: int) -> PolicyData:
    """A small synthetic policy with finite, infinite and saturated times and undefined
    headings."""
    rng = np.random.default_rng(nx * 100 + ny)
    shape = (ny, nx)
    V_shore = rng.uniform(0, 900, shape)
    V_center = rng.uniform(0, 9000, shape)
    V_shore.flat[0], V_center.flat[-1] = np.inf, np.inf
    angle = rng.uniform(-np.pi, np.pi, shape)
    hx, hy = np.cos(angle), np.sin(angle)
    hx.flat[1] = hy.flat[1] = np.nan
    meta = PolicyMeta(
        grid=GridRef(32610, 624000.0, 4210000.0, 2.0, 2.0, nx, ny),
        a_max=1.0,
        b_max=0.3,
        a_push=0.5,
        validity=Validity("time_of_day", 79200.0, 14400.0),
        window="flood",
        path_choice="west",
        mission="fuzz",
        created=CREATED,
    )
    return PolicyData(meta, V_shore, V_center, hx, hy, rng.random(shape) < 0.7)


SMALL_FILES = [
    encode(small_policy(nx, ny), compress=compress)
    for nx, ny in ((2, 2), (3, 5), (9, 4))
    for compress in (True, False)
]


def reseal(data: bytes) -> bytes:
    """``data`` with its header CRC and each section's CRC recomputed where the (possibly
    mutated) lengths still let the sections be found; everything else is left as it is."""
    out = bytearray(data)
    if len(out) < HEADER.size + CRC.size:
        return bytes(out)
    out[HEADER.size : HEADER.size + CRC.size] = CRC.pack(zlib.crc32(out[: HEADER.size]))
    offset = HEADER.size + CRC.size
    for _ in TAGS:
        start = offset + SECTION.size + CRC.size
        if len(out) < start:
            break
        head = bytes(out[offset : offset + SECTION.size])
        stored_length = SECTION.unpack(head)[4]
        if len(out) - start < stored_length:
            break
        crc = zlib.crc32(out[start : start + stored_length], zlib.crc32(head))
        out[offset + SECTION.size : start] = CRC.pack(crc)
        offset = start + stored_length
    return bytes(out)


@st.composite
def mutated(draw, data: bytes, max_edits: int = 3) -> bytes:
    """``data`` with a few edits: bytes replaced, a field-sized run overwritten, bytes inserted
    or deleted, the tail cut or extended; two edits in three after the fixed header."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, max_edits))):
        kind = draw(st.sampled_from(["byte", "run", "insert", "delete", "truncate", "append"]))
        low = draw(st.sampled_from([0, HEADER.size + CRC.size, HEADER.size + CRC.size]))
        last = max(len(out) - 1, 0)
        at = draw(st.integers(min(low, last), last))
        if kind == "byte" and out:
            out[at] ^= draw(st.integers(1, 255))
        elif kind == "run":
            run = draw(st.sampled_from([b"\x00", b"\xff"]) | st.binary(min_size=1, max_size=8))
            width = draw(st.sampled_from([1, 2, 4, 8]))
            out[at : at + width] = (run * width)[:width]
        elif kind == "insert":
            out[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif kind == "delete":
            del out[at : at + draw(st.integers(1, 32))]
        elif kind == "truncate":
            del out[at:]
        else:
            out += draw(st.binary(min_size=1, max_size=16))
    return bytes(out)


def resealed(data: bytes):
    """Mutations of ``data`` that get past the CRCs (mostly) or not (sometimes)."""
    return mutated(data).flatmap(lambda m: st.sampled_from([reseal(m), reseal(m), m]))


# Header fields in struct order, each with values a hostile or broken writer might put there.
DOUBLES = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from(
    [0.0, -0.0, 1e-300, 5e-324, -1.0, 1e308, 86400.0, 360.0]
)
HEADER_FIELDS = [
    st.sampled_from([b"DNPF", b"DNPG", b"\x00" * 4]),
    st.sampled_from([1, 0, 2, 0xFFFF]),
    st.sampled_from([HEADER.size + CRC.size, 0, 0xFFFF]),
    st.sampled_from([32610, 32710, 32601, 32660, 32661, 32700, 4326, 0, 2**32 - 1]),
    st.integers(0, 0xFFFF),
    st.integers(0, 0xFFFF),
    *[DOUBLES] * 11,
    st.integers(-(2**63), 2**63 - 1) | st.sampled_from([0, 1779000000 * 10**6]),
    st.integers(0, 255),
    st.integers(0, 255),
    st.integers(0, 0xFFFF),
    *[
        st.binary(max_size=size).map(lambda raw, size=size: raw.ljust(size, b"\x00"))
        for size in (32, 32, 64)
    ],
]


@st.composite
def header_edits(draw) -> bytes:
    """A small file whose header has a few fields replaced (struct-packed, CRC resealed)."""
    data = draw(st.sampled_from(SMALL_FILES))
    fields = list(HEADER.unpack_from(data))
    for index in draw(st.lists(st.integers(0, len(fields) - 1), min_size=1, max_size=3)):
        fields[index] = draw(HEADER_FIELDS[index])
    return reseal(HEADER.pack(*fields) + data[HEADER.size :])


@st.composite
def laid_out(draw) -> bytes:
    """A file laid out here: a valid small header, then the four sections with arbitrary payload
    codes, each stored raw or compressed (delta-filtered or not), and at most one fault: a
    wrong length, flag, tag or claimed size, a cut zlib stream, or a trailing byte."""
    base = draw(st.sampled_from(SMALL_FILES))
    _, _, _, _, nx, ny, *_ = HEADER.unpack_from(base)
    cells = nx * ny
    fault = draw(st.sampled_from([None, None, None, "length", "flags", "tag", "claim", "cut"]))
    faulty = draw(st.sampled_from(TAGS))
    parts = [base[: HEADER.size + CRC.size]]
    for tag in TAGS:
        bad = fault if tag == faulty else None
        raw_length = (cells + 7) // 8 if tag == b"SAFE" else 2 * cells
        if tag == b"HEAD" and draw(st.booleans()):  # direction-like pairs, some undefined
            pair = st.sampled_from([b"\x80\x80", b"\x7f\x00", b"\x00\x81", b"\x5a\xa6"])
            raw = b"".join(draw(st.lists(pair, min_size=cells, max_size=cells)))
        else:
            raw = draw(st.binary(min_size=raw_length, max_size=raw_length))
            if tag == b"SAFE" and cells % 8 and draw(st.booleans()):  # zero padding bits
                raw = raw[:-1] + bytes([raw[-1] & ((1 << cells % 8) - 1)])
        if bad == "length":
            raw = draw(st.sampled_from([raw[:-1], raw + b"\x00"]))
        flags = draw(st.sampled_from([0, 1, 3] if tag in TAGS[:2] else [0, 1]))
        if bad == "flags":
            flags = draw(st.sampled_from([2, 4, 0x80, 0xFF]))
        stored = zlib.compress(raw, draw(st.integers(0, 9))) if flags & 1 else raw
        if bad == "cut":
            stored = stored[: draw(st.integers(0, max(len(stored) - 1, 0)))]
        claimed = raw_length
        if bad == "claim":
            claimed = draw(st.sampled_from([0, raw_length - 1, raw_length + 1, 2**32 - 1]))
        found = b"XXXX" if bad == "tag" else tag
        head = SECTION.pack(found, flags, bytes(3), claimed, len(stored))
        parts += [head, CRC.pack(zlib.crc32(stored, zlib.crc32(head))), stored]
    if fault is None and draw(st.integers(0, 5)) == 0:
        parts.append(b"\x00")
    return b"".join(parts)


# --- the property -------------------------------------------------------------------------------


def check(data: bytes) -> str:
    """Both readers reject ``data`` with PolicyFormatError, or both accept it and the policy is
    valid; any other exception fails the test. Returns the outcome, digits and quoted or
    bracketed parts blanked, for ``--hypothesis-show-statistics``."""
    try:
        onboard = OnboardPolicy.decode(data)
    except PolicyFormatError as error:
        assert str(error)
        onboard = None
    try:
        policy = decode(data)
    except PolicyFormatError as error:
        assert str(error)
        assert onboard is None, f"the on-board reader accepts what the numpy one rejects: {error}"
        return re.sub(r"[0-9]+|'.*'|\(.*\)", "#", str(error))[:60]
    assert onboard is not None, "the numpy reader accepts what the on-board one rejects"
    assert_valid(policy, onboard)
    return "accepted"


def assert_valid(policy: PolicyData, onboard: OnboardPolicy) -> None:
    grid = policy.meta.grid
    shape = (grid.ny, grid.nx)
    assert grid.nx >= 2 and grid.ny >= 2 and grid.nx * grid.ny <= 1 << 24
    assert onboard.meta == policy.meta
    for V in (policy.V_shore, policy.V_center):
        assert V.shape == shape and not np.isnan(V).any() and (V >= 0).all()
    undefined = np.isnan(policy.hx)
    assert (undefined == np.isnan(policy.hy)).all()
    norm = np.hypot(policy.hx[~undefined], policy.hy[~undefined])
    np.testing.assert_allclose(norm, 1.0, atol=1e-9)
    assert policy.safe.shape == shape and policy.safe.dtype == bool

    again = decode(encode(policy))
    np.testing.assert_array_equal(again.V_shore, policy.V_shore)
    np.testing.assert_array_equal(again.V_center, policy.V_center)
    np.testing.assert_array_equal(again.safe, policy.safe)
    assert (np.isnan(again.hx) == undefined).all()
    cosine = again.hx * policy.hx + again.hy * policy.hy
    assert (cosine[~undefined] >= math.cos(math.radians(0.32))).all()

    for fx, fy in ((0.0, 0.0), (0.5, 0.5), (grid.nx - 1.0, grid.ny - 1.0), (0.25, grid.ny / 2)):
        x, y = grid.x0 + fx * grid.dx, grid.y0 + fy * grid.dy
        for value in (onboard.v_shore_at(x, y), onboard.v_center_at(x, y)):
            assert not math.isnan(value) and value >= 0
        heading = onboard.heading_at(x, y)
        assert heading is None or abs(math.hypot(*heading) - 1) < 1e-9
        onboard.in_danger(x, y)


# --- the tests ----------------------------------------------------------------------------------


def test_the_starting_files_are_valid():
    """The mutations start from files both readers accept."""
    for data in (channel_file(), *SMALL_FILES):
        check(data)
    assert decode(channel_file()).meta.grid.nx == 101


@FUZZ
@given(st.binary(max_size=600))
@example(b"")
@example(b"DNPF\x01\x00\xf8\x00")
def test_arbitrary_bytes(data):
    event(check(data))


@FUZZ
@given(st.binary(max_size=400))
def test_arbitrary_bytes_after_a_valid_magic_and_header_size(tail):
    data = b"DNPF" + struct.pack("<HH", 1, HEADER.size + CRC.size) + tail
    event(check(reseal(data)))


@FUZZ
@given(st.data())
def test_mutated_channel_policy(data):
    event(check(data.draw(resealed(channel_file()))))


@FUZZ
@given(st.sampled_from(SMALL_FILES).flatmap(resealed))
def test_mutated_small_policies(data):
    event(check(data))


@FUZZ
@given(header_edits())
def test_hostile_header_fields(data):
    event(check(data))


@FUZZ
@given(laid_out())
def test_arbitrary_sections(data):
    event(check(data))
