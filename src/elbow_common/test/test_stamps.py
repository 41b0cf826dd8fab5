"""StampGuard: what every consumer refuses by its stamp."""

import pytest

from elbow_common.stamps import StampGuard, split_ns, stamp_problem, stamp_seconds

NOW = 1_800_000_000.0


@pytest.mark.parametrize('sec, nanosec, reason', [
    (1_800_000_000, 1_000_000_000, 'invalid_stamp'), (1_800_000_000, 2 ** 32 - 1, 'invalid_stamp'),
    (1_800_000_000, -1, 'invalid_stamp'), (0, 0, 'unstamped'), (-5, 0, 'unstamped'),
    (1_800_000_001, 0, 'stamp_from_future'), (1_799_999_999, 0, 'stamp_too_old')])
def test_bad_stamps_are_refused_by_reason(sec, nanosec, reason):
    assert StampGuard(0.2, 0.01).check(sec, nanosec, NOW) == reason


def test_order_per_guard_and_the_non_advancing_check():
    guard = StampGuard(0.2, 0.01)
    assert guard.check(1_800_000_000, 0, NOW) is None
    assert guard.check(1_800_000_000, 0, NOW) == 'out_of_order'
    assert guard.check(1_799_999_999, 999_000_000, NOW) == 'out_of_order'
    assert guard.check(1_800_000_000, 5_000_000, NOW + 0.01, advance=False) is None
    assert guard.check(1_800_000_000, 1_000_000, NOW + 0.01) is None  # not moved on by the probe
    guard.reset()
    assert guard.check(1_799_999_999, 900_000_000, NOW) is None


def test_conversions():
    assert split_ns(1_800_000_000_123_456_789) == (1_800_000_000, 123_456_789)
    assert stamp_seconds(1, 500_000_000) == 1.5
    assert stamp_problem(1, 999_999_999) is None
