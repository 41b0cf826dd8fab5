"""Property-based fuzzing of the core, filling what the per-module tests leave out.

Already covered elsewhere (not repeated here): IK -> exact FK round trips on random
workspace poses, single and batch (test_kinematics); PID output finite and within
limits for random gains/errors/dt (test_pid); plant state finite, inside the stroke and
hinge limits, closed valves holding, for random valid duty sequences (test_hydraulics).

Added here:
* exact FK on *arbitrary* elongations (not only IK images): a workspace pose (within
  its documented 0.5 deg slack) that reproduces them to 1 nm, or a clear
  UnreachableLengthsError -- never a wrong or NaN pose;
* the shipped neural FK (onnxruntime, as fk_node runs it) on random workspace poses:
  finite and within its accuracy, and finite for any finite input (fk_node's range
  check then sees numbers, never NaN);
* the control law (IK + two PIDs, as controller_node runs it) under random poses and
  periods: duty finite and in [-1, 1]; a non-finite input raises and changes nothing;
* the plant under random sequences mixing valid and invalid duties/periods: every
  invalid one raises and leaves the state exactly as it was, the state stays finite;
* StampGuard (every node's stamp check): whatever the sequence, it accepts only stamps
  inside [now - max_age, now + max_lead] and strictly newer than the last accepted;
* reference profiles with random parameters: refused at construction, or every
  sample inside the joint ranges.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elbow_control import references
from elbow_control.control_law import ElbowController
from elbow_control.pid import PidGains
from elbow_fk import kinematics as kin
from elbow_fk import network
from elbow_fk.node_tools import StampGuard
from elbow_plant_sim.hydraulics import HydraulicPlant, PlantParams

GEOM = kin.Geometry.from_yaml()
REACH = kin.check_workspace(GEOM)
LMIN, LMAX = float(np.min(REACH['length_min'])), float(np.max(REACH['length_max']))
FK_TOL = math.radians(0.5)  # the node's angle tolerance; the network is within 0.37 deg
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])

theta = st.floats(*GEOM.theta_limits, allow_nan=False)
phi = st.floats(*GEOM.phi_limits, allow_nan=False)
anything = st.floats(allow_nan=True, allow_infinity=True)


# ------------------------------------------------------------------------ kinematics
@settings(max_examples=300, **SETTINGS)
@given(st.floats(LMIN - 0.005, LMAX + 0.005), st.floats(LMIN - 0.005, LMAX + 0.005))
def test_exact_fk_on_arbitrary_lengths_is_right_or_refuses(l1, l2):
    for solver in (kin.forward_kinematics, kin.forward_kinematics_closed_form):
        try:
            pose = np.asarray(solver(GEOM, np.array([l1, l2])))
        except kin.UnreachableLengthsError:
            continue
        assert np.all(np.isfinite(pose))
        assert GEOM.in_workspace(pose[0], pose[1], math.radians(0.5) + 1e-9)  # its documented slack
        np.testing.assert_allclose(kin.inverse_kinematics(GEOM, pose[0], pose[1]), [l1, l2],
                                   rtol=0, atol=1e-9)


@pytest.fixture(scope='module')
def onnx_fk():
    return network.OnnxForwardKinematics(network.DEFAULT_MODEL)


@settings(max_examples=200, **SETTINGS)
@given(theta, phi)
def test_neural_fk_is_finite_and_accurate_on_random_poses(onnx_fk, t, p):
    lengths = kin.inverse_kinematics(GEOM, t, p)
    angles = np.asarray(onnx_fk(np.asarray(lengths, dtype=float)))
    assert np.all(np.isfinite(angles))
    assert abs(angles[0] - t) < FK_TOL and abs(angles[1] - p) < FK_TOL
    refined = kin.newton_step(GEOM, np.asarray(lengths, dtype=float), angles)  # fk_node's default
    assert abs(refined[0] - t) < math.radians(0.05) and abs(refined[1] - p) < math.radians(0.05)


@settings(max_examples=200, **SETTINGS)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0))
def test_neural_fk_output_is_finite_for_any_finite_input(onnx_fk, l1, l2):
    """Even 1 m rods (a mm/m mix-up): numbers come out, which fk_node's checks then refuse."""
    assert np.all(np.isfinite(onnx_fk(np.array([l1, l2]))))


# ------------------------------------------------------------------------ control law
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
@given(gains, steps, st.sampled_from([math.nan, math.inf, -math.inf]), st.integers(0, 4),
       st.integers(0, 39))
def test_control_law_refuses_non_finite_input_without_changing_state(g, seq, bad, where, at):
    law = ElbowController(GEOM, g)
    for k, (rt, rp, mt, mp, dt) in enumerate(seq):
        if k == at % len(seq):
            before = copy.deepcopy(law.pids)
            args = [rt, rp, mt, mp, dt]
            args[where] = bad
            with pytest.raises(ValueError):
                law.update((args[0], args[1]), (args[2], args[3]), args[4])
            twin = ElbowController(GEOM, g)
            twin.pids = before
            a = law.update((rt, rp), (mt, mp), dt)
            b = twin.update((rt, rp), (mt, mp), dt)
            assert a.duty == b.duty  # the refused call left no trace
        else:
            law.update((rt, rp), (mt, mp), dt)


# ------------------------------------------------------------------------ plant
@pytest.fixture(scope='module')
def plant_params():
    return PlantParams.from_yaml()


junk_duty = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 1.0000001, -1.5, 7.0]),
                      st.floats(1.0, 1e300, exclude_min=True))
step_in = st.one_of(
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.sampled_from([1e-3, 5e-4, 2e-3])),
    st.tuples(junk_duty, st.floats(-1.0, 1.0), st.just(1e-3)),
    st.tuples(st.floats(-1.0, 1.0), junk_duty, st.just(1e-3)),
    st.tuples(st.just(0.5), st.just(0.5), st.sampled_from([0.0, -1e-3, math.nan, math.inf])))  # 0 is valid


@settings(max_examples=60, **SETTINGS)
@given(st.lists(step_in, min_size=1, max_size=60))
def test_plant_refuses_invalid_input_and_stays_finite(plant_params, seq):
    plant = HydraulicPlant(plant_params, GEOM)
    for f1, f2, dt in seq:
        valid = all(math.isfinite(v) and abs(v) <= 1.0 for v in (f1, f2)) and math.isfinite(dt) and dt >= 0
        state = (plant.lengths.copy(), plant.velocities.copy(), plant.time)
        if valid:
            plant.step((f1, f2), dt)
        else:
            with pytest.raises(ValueError):
                plant.step((f1, f2), dt)
            assert np.array_equal(plant.lengths, state[0]) and np.array_equal(plant.velocities, state[1])
            assert plant.time == state[2]
        assert np.all(np.isfinite(plant.lengths)) and np.all(np.isfinite(plant.velocities))
        assert np.all(plant.lengths >= np.array(plant_params.stroke_min_m))
        assert np.all(plant.lengths <= np.array(plant_params.stroke_max_m))


# ------------------------------------------------------------------------ stamps
@settings(max_examples=300, **SETTINGS)
@given(st.floats(0.001, 10.0), st.floats(0.0, 1.0),
       st.lists(st.tuples(st.one_of(st.floats(-5.0, 5.0), st.sampled_from([math.nan, math.inf, -math.inf,
                                                                          -1e9])),
                          st.floats(0.0, 0.05)), min_size=1, max_size=50))
def test_stamp_guard_accepts_only_fresh_newer_stamps(max_age, max_lead, seq):
    guard = StampGuard(max_age, max_lead)
    now, last = 1000.0, -math.inf
    for offset, advance in seq:
        now += advance
        stamp = now + offset
        reason = guard.check(stamp, now)
        if reason is None:
            assert math.isfinite(stamp) and stamp > 0
            assert now - max_age <= stamp <= now + max_lead
            assert stamp > last
            last = stamp
        else:
            assert reason in ('unstamped', 'stamp_from_future', 'stamp_too_old', 'out_of_order')
            fresh = math.isfinite(stamp) and stamp > 0 and now - max_age <= stamp <= now + max_lead
            assert not fresh or stamp <= last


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


def test_stamp_guard_follows_run_time_parameter_changes():
    from rclpy.parameter import Parameter

    class FakeNode:  # what follow() uses of a Node
        def add_post_set_parameters_callback(self, callback):
            self.callback = callback

    node = FakeNode()
    guard = StampGuard(0.2, 0.01).follow(node)
    assert guard.check(99.75, 100.0) == 'stamp_too_old'
    node.callback([Parameter('max_stamp_age_s', value=0.5), Parameter('max_stamp_lead_s', value=0.1)])
    assert guard.check(99.75, 100.0) is None
    assert guard.check(100.05, 100.0) is None  # within the new 0.1 s lead
    reference = StampGuard(0.5, 0.01).follow(node, age_key='reference_timeout_s')
    node.callback([Parameter('reference_timeout_s', value=0.1), Parameter('max_stamp_age_s', value=9.0)])
    assert reference.max_age_s == 0.1
