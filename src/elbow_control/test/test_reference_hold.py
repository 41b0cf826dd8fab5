"""controller_node's first-order hold between reference samples (control_law.ReferenceExtrapolator).

The reference arrives at 100 Hz and the loop runs at 1 kHz. What must hold: on a ramp the
hold reproduces the ramp between samples; a jump (a step profile, a restarted profile) is
held, never continued; nothing outside the joint ranges is produced; horizon 0 is the
plain hold. (That in the closed loop a 100 Hz reference with the hold tracks the paper's
trapezoids nearly as well as the continuous one: elbow_eval/test/test_offline_loop.py.)
"""

import math

import pytest

from elbow_control.control_law import ReferenceExtrapolator

LIMITS = ((math.radians(-70.0), math.radians(70.0)), (0.0, math.radians(90.0)))


def hold(horizon=0.02, max_rate=3.0):
    return ReferenceExtrapolator(LIMITS, horizon, max_rate)


def test_ramp_is_continued_between_samples():
    h = hold()
    rate = (0.4, -0.3)  # rad/s
    for k in range(3):
        t = 1.0 + 0.01 * k
        h.add(t, 0.2 + rate[0] * (t - 1.0), 0.8 + rate[1] * (t - 1.0))
    for ahead in (0.0, 0.001, 0.005, 0.0099):
        theta, phi = h.at(1.02 + ahead)
        assert theta == pytest.approx(0.2 + rate[0] * (0.02 + ahead), abs=1e-12)
        assert phi == pytest.approx(0.8 + rate[1] * (0.02 + ahead), abs=1e-12)


def test_extension_stops_at_the_horizon():
    h = hold(horizon=0.02)
    h.add(0.0, 0.0, 0.5)
    h.add(0.01, 0.01, 0.5)  # 1 rad/s on theta
    assert h.at(0.03)[0] == pytest.approx(0.03)
    assert h.at(0.5)[0] == pytest.approx(0.03)  # no reference for 0.49 s: extended 20 ms only


def test_a_jump_is_held_not_continued():
    h = hold(max_rate=3.0)
    h.add(0.0, 0.0, 0.17)
    h.add(0.01, 0.52, 0.87)  # the step profile: 30 / 40 deg in one sample
    assert h.at(0.015) == (0.52, 0.87)
    h.add(0.02, 0.52, 0.87)
    assert h.at(0.025) == (0.52, 0.87)


def test_a_pause_between_samples_is_not_a_slope():
    h = hold(horizon=0.02)
    h.add(0.0, 0.0, 0.5)
    h.add(1.0, 0.1, 0.5)  # a second apart: no slope from these two
    assert h.at(1.01) == (0.1, 0.5)


def test_nothing_outside_the_joint_range_is_produced():
    h = hold()
    top = math.radians(90.0)
    h.add(0.0, 0.0, top - 0.004)
    h.add(0.01, 0.0, top)  # a ramp ending exactly at the joint limit
    assert h.at(0.015) == (0.0, top)  # its continuation would leave [0, 90] deg: held
    assert h.held_outside_limits == 1


def test_measurement_older_than_the_sample_gets_the_sample():
    h = hold()
    h.add(0.0, 0.0, 0.5)
    h.add(0.01, 0.01, 0.5)
    assert h.at(0.005) == (0.01, 0.5)


def test_zero_horizon_is_the_plain_hold():
    h = hold(horizon=0.0)
    h.add(0.0, 0.0, 0.5)
    h.add(0.01, 0.01, 0.5)
    assert h.at(0.019) == (0.01, 0.5)


def test_runtime_changes_take_effect():
    h = hold()
    h.add(0.0, 0.0, 0.5)
    h.add(0.01, 0.01, 0.5)
    assert h.at(0.015) == pytest.approx((0.015, 0.5))
    h.max_horizon_s = 0.0
    assert h.at(0.015) == (0.01, 0.5)  # at once: the plain hold
    h.max_horizon_s = 0.02
    h.max_rate_rad_s = 0.5
    h.add(0.02, 0.03, 0.5)  # 2 rad/s: a step for the new limit
    assert h.at(0.025) == (0.03, 0.5)
