"""elbow_control.control_law: the law (IK + two PIDs), the gentle return, and property-based
fuzzing of the law and of the reference profiles (ported from the old tests/test_fuzz.py;
its kinematics, network, plant and StampGuard parts belong to those packages).

* the control law under random gains, poses and periods: duty finite and in [-1, 1]; a
  non-finite input or a bad period raises and changes nothing (the PID snapshots are equal);
* reference profiles with random parameters: refused at construction, or every sample
  inside the joint ranges.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elbow_control import references
from elbow_control.control_law import ElbowController, GentleReturn
from elbow_control.pid import Pid, PidGains
from elbow_fk import kinematics as kin

GEOM = kin.Geometry.from_yaml()
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
GAINS = PidGains(kp=1500.0, ki=30000.0, kd=0.0)

theta = st.floats(*GEOM.theta_limits, allow_nan=False)
phi = st.floats(*GEOM.phi_limits, allow_nan=False)


# ------------------------------------------------------------------------ the law
def test_error_is_eq5_and_a_short_piston_is_extended():
    law = ElbowController(GEOM, PidGains(kp=100.0, ki=0.0, kd=0.0))
    reference, measured = (0.1, 0.8), (0.1, 0.7)
    out = law.update(reference, measured, 0.001)
    l_ref = np.array(kin.inverse_kinematics_single(GEOM, *reference))
    l_meas = np.array(kin.inverse_kinematics_single(GEOM, *measured))
    np.testing.assert_allclose(out.reference_length, l_ref)
    np.testing.assert_allclose(out.measured_length, l_meas)
    np.testing.assert_allclose(out.error, l_meas - l_ref)  # errorl_i = l_i - l_i*
    # the lengths the law works on are the numpy IK's (Eq. 1-3), in plain floats
    np.testing.assert_allclose(out.reference_length, kin.inverse_kinematics(GEOM, *reference),
                               rtol=0, atol=1e-15)
    assert all(type(v) is float for v in (*out.reference_length, *out.measured_length, *out.error))
    for k in range(2):  # duty = kp (l* - l): positive where the piston is too short
        assert out.duty[k] == pytest.approx(100.0 * (l_ref[k] - l_meas[k]))
        assert np.sign(out.duty[k]) == np.sign(-out.error[k])


def test_law_is_two_independent_pids_with_derivative_on_measurement():
    g = PidGains(kp=300.0, ki=2000.0, kd=0.5, derivative_filter_tau=0.01)
    law, pids = ElbowController(GEOM, g), (Pid(g), Pid(g))
    for k in range(20):
        ref, meas = (0.2, 0.5 + 0.01 * k), (0.19, 0.49 + 0.011 * k)
        out = law.update(ref, meas, 0.001)
        for i in range(2):
            assert out.pid[i] == pids[i].update(-out.error[i], 0.001, out.measured_length[i])


def test_set_gains_and_reset_reach_both_pids():
    law = ElbowController(GEOM, GAINS)
    law.update((0.0, 0.5), (0.0, 0.49), 0.001)
    law.set_gains(GAINS.replace(kp=10.0))
    assert all(p.gains.kp == 10.0 for p in law.pids)
    assert any(s.integral != 0.0 for s in law.states)
    law.reset()
    assert all(s.integral == 0.0 and s.previous_measurement is None for s in law.states)


gains = st.builds(lambda kp, ki, kd, tau, mode: PidGains(kp=kp, ki=ki, kd=kd, u_min=-1.0, u_max=1.0,
                                                         derivative_filter_tau=tau, antiwindup=mode,
                                                         tracking_time_constant=0.0),
                  st.floats(0.0, 10000.0), st.floats(0.0, 100000.0), st.floats(0.0, 100.0),
                  st.floats(0.0, 1.0), st.sampled_from(['back_calculation', 'conditional_integration',
                                                        'none']))
steps = st.lists(st.tuples(theta, phi, theta, phi, st.floats(1e-4, 0.1)), min_size=1, max_size=40)


@settings(max_examples=150, **SETTINGS)
@given(gains, steps)
def test_control_law_duty_bounded_for_random_poses_and_periods(g, seq):
    law = ElbowController(GEOM, g)
    for rt, rp, mt, mp, dt in seq:
        out = law.update((rt, rp), (mt, mp), dt)
        assert all(math.isfinite(u) and -1.0 <= u <= 1.0 for u in out.duty)
        assert np.all(np.isfinite(out.error))


@settings(max_examples=100, **SETTINGS)
@given(gains, steps, st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1e-3]),
       st.integers(0, 4), st.integers(0, 39))
def test_control_law_refuses_bad_input_without_changing_state(g, seq, bad, where, at):
    """A non-finite pose value, or a period that is not > 0, anywhere in a sequence."""
    if where < 4 and math.isfinite(bad):
        bad = math.nan  # 0 and -1e-3 are valid angles: only bad as a period
    law = ElbowController(GEOM, g)
    for k, (rt, rp, mt, mp, dt) in enumerate(seq):
        if k == at % len(seq):
            before = law.states
            args = [rt, rp, mt, mp, dt]
            args[where] = bad
            with pytest.raises(ValueError):
                law.update((args[0], args[1]), (args[2], args[3]), args[4])
            assert law.states == before  # the refused call left no trace
        law.update((rt, rp), (mt, mp), dt)


# ------------------------------------------------------------------------ gentle return
def test_gentle_return_starts_at_the_measured_pose_and_moves_at_the_rate():
    gentle = GentleReturn(0.5)
    assert not gentle.joining and gentle((0.3, 0.4), 0.01) == (0.3, 0.4)  # not started: live
    gentle.start((0.0, 1.0))
    assert gentle.joining
    tracked = [gentle((0.2, 0.9), 0.01) for _ in range(50)]
    # theta moves 0.005 rad per 10 ms towards 0.2, phi 0.005 towards 0.9
    assert tracked[0] == pytest.approx((0.005, 0.995))
    assert tracked[9] == pytest.approx((0.05, 0.95))
    assert tracked[19] == pytest.approx((0.1, 0.9))  # phi has arrived and stays
    assert tracked[39] == (0.2, 0.9) and not gentle.joining  # caught up: the live reference
    assert gentle((0.5, 0.5), 0.01) == (0.5, 0.5)  # and from then on it is the live one


def test_gentle_return_follows_a_moving_reference_never_faster_than_the_rate():
    gentle = GentleReturn(0.35)
    gentle.start((0.0, 0.2))
    previous, dt = (0.0, 0.2), 0.001
    for k in range(5000):
        live = (0.3 + 0.2 * math.sin(k * dt), 1.2 - 0.1 * k * dt)  # moving on both joints
        out = gentle(live, dt)
        assert abs(out[0] - previous[0]) <= 0.35 * dt + 1e-15
        assert abs(out[1] - previous[1]) <= 0.35 * dt + 1e-15
        previous = out
    assert not gentle.joining


def test_gentle_return_rate_change_applies_at_once_and_bad_dt_does_not_move():
    gentle = GentleReturn(0.35)
    gentle.start((0.0, 0.5))
    assert gentle((1.0, 0.5), 0.0) == (0.0, 0.5)  # no time passed, no motion
    gentle.max_rate_rad_s = 0.1
    assert gentle((1.0, 0.5), 0.01) == pytest.approx((0.001, 0.5))


# ------------------------------------------------------------------------ references
angle = st.floats(-2 * math.pi, 2 * math.pi)
time_s = st.floats(0.0, 20.0)


@settings(max_examples=200, **SETTINGS)
@given(st.sampled_from(['trapezoid', 'step', 'sine', 'constant']), st.data())
def test_reference_profiles_stay_in_the_joint_ranges_or_are_refused(kind, data):
    params = {}
    for key, default in references.PROFILE_DEFAULTS[kind].items():
        if isinstance(default, int) and not isinstance(default, bool):
            params[key] = data.draw(st.integers(0, 3), label=key)
        elif key.endswith('_rad'):
            params[key] = data.draw(angle, label=key)
        elif key.endswith('_hz'):
            params[key] = data.draw(st.floats(0.0, 5.0), label=key)
        else:
            params[key] = data.draw(time_s, label=key)
    try:
        profile = references.make_profile(kind, params)
    except references.ReferenceError:
        return
    (tlo, thi), (plo, phi_hi) = references.DEFAULT_LIMITS
    eps = 1e-9
    horizon = min(profile.duration, 1e4) if math.isfinite(profile.duration) else 60.0
    ts = np.concatenate([np.linspace(0.0, horizon + 1.0, 400), data.draw(
        st.lists(st.floats(0.0, horizon + 1.0), max_size=20), label='t')])
    values = np.asarray(profile.sample(ts))
    assert np.all(np.isfinite(values))
    assert np.all(values[:, 0] >= tlo - eps) and np.all(values[:, 0] <= thi + eps)
    assert np.all(values[:, 1] >= plo - eps) and np.all(values[:, 1] <= phi_hi + eps)
