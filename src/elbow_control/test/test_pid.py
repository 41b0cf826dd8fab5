"""elbow_control.pid: terms, limits, anti-windup, derivative handling, reset, gain changes."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from elbow_common.params import defaults
from elbow_control import pid as pidmod
from elbow_control.pid import DualPid, Pid, PidGains, PidOutput, PidState
from elbow_control.supervisor import controller_params, gains_from

DT = 0.01


def gains(**kw):
    base = dict(kp=0.0, ki=0.0, kd=0.0, derivative_filter_tau=0.0, antiwindup='none')
    base.update(kw)
    return PidGains(**base)


# ------------------------------------------------------------------------------ terms
def test_proportional_term():
    out = Pid(gains(kp=2.0)).update(0.3, DT)
    assert isinstance(out, PidOutput)
    assert out.p == pytest.approx(0.6)
    assert out.i == 0.0 and out.d == 0.0
    assert out.u == pytest.approx(0.6)
    assert out.saturated is False


def test_integral_term_accumulates_ki_e_dt():
    pid = Pid(gains(ki=10.0))
    outs = [pid.update(0.02, DT) for _ in range(3)]
    assert [o.i for o in outs] == pytest.approx([0.002, 0.004, 0.006])
    assert outs[-1].u == pytest.approx(0.006)
    assert pid.integral == pytest.approx(0.006)
    # a negative error integrates down
    assert pid.update(-0.06, DT).i == pytest.approx(0.0, abs=1e-15)


def test_derivative_term_unfiltered_on_error():
    pid = Pid(gains(kd=0.5))
    first = pid.update(0.0, DT)
    assert first.d == 0.0
    assert pid.update(0.01, DT).d == pytest.approx(0.5 * 0.01 / DT)
    assert pid.update(0.01, DT).d == pytest.approx(0.0)


def test_first_sample_has_no_derivative_kick():
    assert Pid(gains(kd=1.0)).update(0.05, DT).d == 0.0
    assert Pid(gains(kd=1.0)).update(0.05, DT, measurement=0.02).d == 0.0


def test_derivative_filter_first_order_values():
    tau = 0.03
    pid = Pid(gains(kd=0.5, derivative_filter_tau=tau))
    pid.update(0.0, DT)
    alpha = DT / (tau + DT)
    df = 0.0
    for k in range(1, 6):  # a ramp: raw rate 1 /s
        df += (1.0 - df) * alpha
        assert pid.update(0.01 * k, DT).d == pytest.approx(0.5 * df)
    assert 0.5 * df < 0.5  # still below the unfiltered value


def test_derivative_on_measurement_sign():
    # error = setpoint - measurement: a rising measurement at constant setpoint gives a
    # falling error, so the derivative contribution must be negative in both modes.
    on_err, on_meas = Pid(gains(kd=1.0)), Pid(gains(kd=1.0))
    on_err.update(0.0, DT)
    on_meas.update(0.0, DT, measurement=0.5)
    d_err = on_err.update(-0.001, DT).d
    d_meas = on_meas.update(-0.001, DT, measurement=0.501).d
    assert d_err == pytest.approx(-0.1)
    assert d_meas == pytest.approx(d_err)


def test_output_is_sum_of_terms():
    pid = Pid(gains(kp=3.0, ki=2.0, kd=0.1, derivative_filter_tau=0.02))
    for e in (0.01, 0.02, 0.015, -0.01):
        out = pid.update(e, DT)
        assert out.u == pytest.approx(out.p + out.i + out.d)


# ----------------------------------------------------------------------- saturation
@pytest.mark.parametrize('u_min,u_max', [(-1.0, 1.0), (-0.5, 0.8)])
def test_output_clamped_with_flag(u_min, u_max):
    g = gains(kp=100.0, u_min=u_min, u_max=u_max)
    hi = Pid(g).update(1.0, DT)
    lo = Pid(g).update(-1.0, DT)
    assert hi.u == u_max and hi.saturated
    assert lo.u == u_min and lo.saturated
    assert hi.p == pytest.approx(100.0)  # the terms are reported unclamped
    inside = Pid(g).update(0.004, DT)
    assert inside.u == pytest.approx(0.4) and not inside.saturated


def test_output_exactly_at_limit_is_not_saturated():
    out = Pid(gains(kp=1.0)).update(1.0, DT)
    assert out.u == 1.0 and not out.saturated


def _windup_then_reverse(mode):
    pid = Pid(gains(kp=1.0, ki=10.0, antiwindup=mode))
    for _ in range(500):  # 5 s of a large positive error: saturated at +1 throughout
        out = pid.update(1.0, DT)
        assert out.u == 1.0
    integral = pid.integral
    steps = 0
    while pid.update(-0.5, DT).u >= 1.0:
        steps += 1
        assert steps < 5000
    return integral, steps


@pytest.mark.parametrize('mode', ['back_calculation', 'conditional_integration'])
def test_antiwindup_bounds_integral_and_leaves_saturation_promptly(mode):
    integral, steps = _windup_then_reverse(mode)
    none_integral, none_steps = _windup_then_reverse('none')
    assert abs(integral) <= 1.5  # bounded near the output range
    assert steps <= 2  # leaves +1 within 20 ms of the error reversing
    # without anti-windup the integral winds up (10 * 1 * 5 s = 50) and the output
    # stays at +1 for seconds after the reversal
    assert none_integral == pytest.approx(50.0)
    assert none_steps >= 500


def test_back_calculation_default_tracking_time_constant():
    assert PidGains(kp=100, ki=50, kd=0.5).effective_tracking_time_constant == pytest.approx(0.1)
    assert PidGains(kp=100, ki=50, kd=0.0).effective_tracking_time_constant == pytest.approx(2.0)
    assert PidGains(kp=100, ki=50, kd=0.5, tracking_time_constant=0.3) \
        .effective_tracking_time_constant == 0.3


def test_back_calculation_tracks_toward_limit():
    # in saturation the integral settles where u_unsat - u_max = ki * e * Tt
    g = gains(kp=1.0, ki=10.0, antiwindup='back_calculation', tracking_time_constant=0.1)
    pid = Pid(g)
    for _ in range(1000):
        out = pid.update(1.0, DT)
    assert out.p + pid.integral - 1.0 == pytest.approx(10.0 * 1.0 * 0.1, rel=0.15)


def test_back_calculation_stable_when_dt_exceeds_tracking_time():
    pid = Pid(gains(kp=1.0, ki=10.0, antiwindup='back_calculation', tracking_time_constant=1e-4))
    for _ in range(100):
        out = pid.update(1.0, DT)
        assert abs(pid.integral) < 2.0 and math.isfinite(out.i)


def test_i_clamp_bounds_integral_even_without_antiwindup():
    pid = Pid(gains(ki=10.0, i_clamp=0.3))
    for _ in range(1000):
        pid.update(1.0, DT)
    assert pid.integral == pytest.approx(0.3)
    for _ in range(1000):
        pid.update(-1.0, DT)
    assert pid.integral == pytest.approx(-0.3)


# -------------------------------------------------------------------- derivative kick
def _setpoint_step(use_measurement):
    """Constant plant output y; the setpoint steps 0 -> 10 mm at sample 5."""
    pid = Pid(gains(kp=50.0, kd=2.0, u_min=-1e9, u_max=1e9))
    y = 0.03
    ds = []
    for k in range(10):
        r = 0.03 + (0.01 if k >= 5 else 0.0)
        out = pid.update(r - y, DT, measurement=y if use_measurement else None)
        ds.append(out.d)
    return ds


def test_derivative_on_measurement_has_no_kick_on_setpoint_step():
    assert max(abs(d) for d in _setpoint_step(True)) == 0.0
    kick = _setpoint_step(False)
    assert kick[5] == pytest.approx(2.0 * 0.01 / DT)  # the kick the measurement path avoids


def test_filtered_derivative_smaller_spike_on_noise():
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1e-4, 500)

    def peak(tau):
        pid = Pid(gains(kd=1.0, derivative_filter_tau=tau, u_min=-1e9, u_max=1e9))
        return max(abs(pid.update(float(e), 0.001).d) for e in noise)

    raw, filtered = peak(0.0), peak(0.02)
    assert filtered < raw / 5


# --------------------------------------------------------------------- reset / gains
def test_reset_makes_next_outputs_equal_a_fresh_pid():
    g = PidGains(kp=80.0, ki=40.0, kd=0.4, derivative_filter_tau=0.02)
    used = Pid(g)
    for k in range(200):
        used.update(0.02 * math.sin(k / 10), DT, measurement=0.03 + 0.001 * k)
    assert used.integral != 0.0
    used.reset()
    assert used.integral == 0.0
    fresh = Pid(g)
    for k in range(20):
        e, y = 0.005 * k, 0.01 - 0.0003 * k
        assert used.update(e, DT, y) == fresh.update(e, DT, y)


def test_set_gains_changes_ki_without_bump():
    g = PidGains(kp=100.0, ki=50.0, kd=0.5, derivative_filter_tau=0.02)
    pid = Pid(g)
    for _ in range(100):  # build an integral
        pid.update(0.004, DT, measurement=0.03)
    for _ in range(20):  # then hold a zero error: u = i, constant
        before = pid.update(0.0, DT, measurement=0.03)
    assert before.i > 0.1 and before.u == pytest.approx(before.i)
    pid.set_gains(g.replace(ki=200.0))
    after = pid.update(0.0, DT, measurement=0.03)
    assert after.u == before.u  # continuous: the stored integral contribution is kept
    # and the new ki acts from now on
    nxt = pid.update(0.001, DT, measurement=0.03)
    assert nxt.i - after.i == pytest.approx(200.0 * 0.001 * DT)


def test_set_gains_with_ki_change_under_nonzero_error_has_no_jump():
    g = PidGains(kp=100.0, ki=50.0, kd=0.0)
    pid, ref = Pid(g), Pid(g)
    for _ in range(50):
        pid.update(0.002, DT)
        ref.update(0.002, DT)
    pid.set_gains(g.replace(ki=500.0))
    jump = pid.update(0.002, DT).u - ref.update(0.002, DT).u
    # only the next integration increment differs: (500 - 50) * e * dt
    assert jump == pytest.approx(450.0 * 0.002 * DT)


def test_set_gains_applies_new_i_clamp_and_limits():
    pid = Pid(gains(ki=10.0))
    for _ in range(100):
        pid.update(1.0, DT)
    pid.set_gains(gains(ki=10.0, i_clamp=0.2, u_max=0.1))
    assert pid.integral == pytest.approx(0.2)
    assert pid.update(0.0, DT).u == 0.1


# ------------------------------------------------------------------------ bad inputs
@pytest.mark.parametrize('error', [math.nan, math.inf, -math.inf, 'x', None])
def test_non_finite_error_rejected(error):
    with pytest.raises(ValueError, match='error'):
        Pid(gains(kp=1.0)).update(error, DT)


@pytest.mark.parametrize('dt', [0.0, -0.01, math.nan, math.inf])
def test_bad_dt_rejected(dt):
    with pytest.raises(ValueError, match='dt'):
        Pid(gains(kp=1.0)).update(0.1, dt)


@pytest.mark.parametrize('y', [math.nan, math.inf])
def test_non_finite_measurement_rejected(y):
    with pytest.raises(ValueError, match='measurement'):
        Pid(gains(kp=1.0)).update(0.1, DT, measurement=y)


def test_rejected_update_leaves_state_untouched():
    g = PidGains(kp=10.0, ki=5.0, kd=0.2, derivative_filter_tau=0.01)
    a, b = Pid(g), Pid(g)
    for k in range(10):
        a.update(0.001 * k, DT, 0.01)
        b.update(0.001 * k, DT, 0.01)
    for bad in ((math.nan, DT, 0.01), (0.1, 0.0, 0.01), (0.1, DT, math.inf)):
        before = a.state
        with pytest.raises(ValueError):
            a.update(*bad)
        assert a.state == before
    assert a.update(0.02, DT, 0.012) == b.update(0.02, DT, 0.012)


@pytest.mark.parametrize('field,value', [
    ('kp', math.nan), ('ki', math.inf), ('kd', -1.0), ('kp', -0.1),
    ('u_min', math.nan), ('u_max', -2.0), ('derivative_filter_tau', -0.01),
    ('tracking_time_constant', -1.0), ('antiwindup', 'clamp'), ('i_clamp', 0.0),
    ('i_clamp', math.inf), ('kp', '1.0'), ('ki', True),
])
def test_gain_validation_names_the_field(field, value):
    kwargs = dict(kp=1.0, ki=1.0, kd=0.0)
    kwargs[field] = value
    with pytest.raises(ValueError, match=field):
        PidGains(**kwargs)


def test_gain_validation_u_min_below_u_max():
    with pytest.raises(ValueError, match='u_min'):
        PidGains(kp=1, ki=0, kd=0, u_min=0.5, u_max=0.5)


def test_pid_requires_gains_object():
    with pytest.raises(TypeError):
        Pid(dict(kp=1.0, ki=0.0, kd=0.0))


# ---------------------------------------------------------------------------- fuzz
finite = st.floats(allow_nan=False, allow_infinity=False)
gain = st.one_of(st.just(0.0), st.floats(min_value=0.0, max_value=1e6),
                 st.floats(min_value=0.0, max_value=1e300))


@settings(max_examples=300, deadline=None)
@given(kp=gain, ki=gain, kd=gain,
       tau=st.floats(min_value=0.0, max_value=1e3),
       tt=st.floats(min_value=0.0, max_value=1e3),
       mode=st.sampled_from(pidmod.ANTIWINDUP_MODES),
       steps=st.lists(st.tuples(finite, st.floats(min_value=1e-300, max_value=1e6),
                                st.one_of(st.none(), finite)), min_size=1, max_size=30))
def test_fuzz_output_always_finite_and_within_limits(kp, ki, kd, tau, tt, mode, steps):
    pid = Pid(PidGains(kp=kp, ki=ki, kd=kd, derivative_filter_tau=tau, antiwindup=mode,
                       tracking_time_constant=tt))
    for e, dt, y in steps:
        out = pid.update(e, dt, y)
        assert -1.0 <= out.u <= 1.0
        assert all(math.isfinite(v) for v in (out.u, out.p, out.i, out.d))
        if mode != 'back_calculation':  # (back-calculation reports i after its correction)
            assert out.saturated == (not -1.0 <= out.p + out.i + out.d <= 1.0)


# --------------------------------------------------------------------------- dual / params
def test_dual_pid_matches_two_pids_and_checks_both_inputs_first():
    g = PidGains(kp=100.0, ki=50.0, kd=0.5, derivative_filter_tau=0.02)
    dual, a, b = DualPid(g), Pid(g), Pid(g)
    for k in range(30):
        e = (0.001 * k, -0.002 * k)
        y = (0.03 + 0.0001 * k, 0.02)
        o1, o2 = dual.update(e, DT, y)
        assert o1 == a.update(e[0], DT, y[0]) and o2 == b.update(e[1], DT, y[1])
    with pytest.raises(ValueError):
        dual.update((0.01, math.nan), DT, (0.03, 0.02))
    # piston 1 did not advance on the rejected cycle
    assert dual.update((0.01, 0.0), DT, (0.03, 0.02))[0] == a.update(0.01, DT, 0.03)


def test_shipped_parameters_build_the_gains():
    """The declared defaults are the shipped values (no controller.yaml any more)."""
    params = defaults(controller_params())
    g = gains_from(params)
    assert g.antiwindup == 'back_calculation'
    assert (g.u_min, g.u_max) == (-1.0, 1.0)
    assert 10.0 <= g.kp <= 10000.0  # error in metres -> duty; inside controller_node's range
    assert g.derivative_filter_tau == params['derivative_filter_tau_s']
    assert g.i_clamp is None
    assert params['measurement_timeout_s'] == 0.05 and params['reference_timeout_s'] == 0.5
    assert params['geometry_file'] == ''
    assert PidGains.from_ros_params(params) == g  # the same gains from the parameter names
    assert PidGains.from_ros_params(g.to_ros_params()) == g


def test_from_ros_params_requires_gains_and_validates():
    with pytest.raises(ValueError, match='kd'):
        PidGains.from_ros_params({'kp': 1.0, 'ki': 1.0})
    with pytest.raises(ValueError, match='antiwindup'):
        PidGains.from_ros_params({'kp': 1.0, 'ki': 1.0, 'kd': 0.0, 'antiwindup': 'legacy'})
    assert PidGains.from_ros_params({'kp': 1.0, 'ki': 1.0, 'kd': 0.0, 'i_clamp': 0.5}).i_clamp == 0.5


# ------------------------------------------------------------------------ state snapshots
def test_state_snapshot_round_trip_reproduces_the_next_outputs():
    g = PidGains(kp=80.0, ki=40.0, kd=0.4, derivative_filter_tau=0.02)
    used = Pid(g)
    for k in range(50):
        used.update(0.01 * math.cos(k / 7), DT, measurement=0.02 + 0.0005 * k)
    snap = used.state
    assert isinstance(snap, PidState) and snap.integral == used.integral != 0.0
    assert snap.previous_measurement == pytest.approx(0.02 + 0.0005 * 49)
    assert snap.previous_error is None
    twin = Pid(g)
    twin.restore(snap)
    assert twin.state == snap
    for k in range(20):
        e, y = 0.003 * k, 0.05 - 0.0002 * k
        assert twin.update(e, DT, y) == used.update(e, DT, y)


def test_state_of_a_fresh_or_reset_pid_is_the_empty_snapshot():
    pid = Pid(gains(kp=1.0, ki=1.0, kd=1.0))
    assert pid.state == PidState()
    pid.update(0.1, DT)
    assert pid.state.previous_error == 0.1 and pid.state.previous_measurement is None
    pid.reset()
    assert pid.state == PidState()


def test_restore_from_recorded_terms_replays_a_cycle():
    """What a controller_state replay does: put back one cycle's integral term and
    measurement, and the next update is the PID law applied once from there."""
    g = PidGains(kp=100.0, ki=50.0, kd=0.0)
    pid = Pid(g)
    first = pid.update(0.002, DT, measurement=0.03)
    second = pid.update(0.0021, DT, measurement=0.0301)
    replay = Pid(g)
    replay.restore(PidState(integral=first.i, previous_measurement=0.03))
    assert replay.update(0.0021, DT, measurement=0.0301) == second


@pytest.mark.parametrize('bad', [
    PidState(integral=math.nan), PidState(filtered_rate=math.inf),
    PidState(previous_error=math.nan), PidState(previous_error=0.1, previous_measurement=0.2),
    PidState(integral='1'),
])
def test_restore_refuses_bad_snapshots_and_keeps_the_state(bad):
    pid = Pid(gains(kp=1.0, ki=10.0))
    pid.update(0.5, DT)
    before = pid.state
    with pytest.raises(ValueError):
        pid.restore(bad)
    assert pid.state == before
    with pytest.raises(TypeError):
        pid.restore((0.0, 0.0, None, None))


def test_restore_applies_the_i_clamp():
    pid = Pid(gains(ki=1.0, i_clamp=0.3))
    pid.restore(PidState(integral=5.0))
    assert pid.integral == 0.3
