"""What a storable fix is: one check for every telemetry protocol."""

from datetime import UTC, datetime, timedelta, timezone

import pytest

from app.core.fixes import EARLIEST, FUTURE_TOLERANCE, Fix, check_fix

NOW = datetime(2026, 6, 1, 12, 0, tzinfo=UTC)
GOOD = Fix(t=NOW - timedelta(seconds=30), lat=38.24, lon=-121.52, mode="drift", seq=7)


def test_good_fix_is_normalised_to_utc():
    local = timezone(timedelta(hours=-7))
    fix = check_fix(Fix(t=GOOD.t.astimezone(local), lat=38, lon=-121, mode="actuate"), NOW)
    assert isinstance(fix, Fix)
    assert fix.t.utcoffset() == timedelta(0) and fix.t == GOOD.t
    assert isinstance(fix.lat, float) and isinstance(fix.lon, float)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"lat": float("nan")}, "lat must be finite"),
        ({"lon": float("inf")}, "lon must be finite"),
        ({"lat": 91.0}, "outside"),
        ({"lon": -180.5}, "outside"),
        ({"lat": "38.2"}, "must be a number"),
        ({"lat": True}, "must be a number"),
        ({"lat": 0.0, "lon": 0.0}, "without a fix"),
        ({"t": datetime(1970, 1, 1, tzinfo=UTC)}, "before 2010"),
        ({"t": EARLIEST - timedelta(seconds=1)}, "before 2010"),
        ({"t": datetime(2100, 1, 1, tzinfo=UTC)}, "in the future"),
        ({"t": NOW + FUTURE_TOLERANCE + timedelta(seconds=1)}, "in the future"),
        ({"t": datetime(2026, 6, 1)}, "timezone-aware"),
        ({"mode": "DROP TABLE fixes;--"}, "mode must be one of"),
        ({"seq": -1}, "seq must be"),
        ({"seq": 2**63}, "seq must be"),
        ({"policy_sha": "XYZ"}, "policy_sha"),
        ({"policy_sha": "ABCDEF12"}, "policy_sha"),
        ({"battery_v": -1.0}, "battery_v"),
        ({"hdop": float("nan")}, "hdop"),
        ({"sats": 300}, "sats"),
        ({"sats": 4.5}, "sats must be an integer"),
    ],
)
def test_bad_fixes_are_rejected_with_the_reason(changes, reason):
    fields = {**GOOD.__dict__, **changes}
    result = check_fix(Fix(**fields), NOW)
    assert isinstance(result, str) and reason in result


def test_edges_are_accepted():
    at_limit = Fix(**{**GOOD.__dict__, "t": NOW + FUTURE_TOLERANCE, "policy_sha": "ab" * 32})
    assert isinstance(check_fix(at_limit, NOW), Fix)
    assert isinstance(check_fix(Fix(**{**GOOD.__dict__, "t": EARLIEST}), NOW), Fix)
