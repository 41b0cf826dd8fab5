"""elbow_control.trajectory: validation of joint trajectories (every refusal class) and the
reference an accepted one gives (join, linear and cubic Hermite segments, hold)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elbow_common.names import JOINT_NAMES, PHI_JOINT, THETA_JOINT
from elbow_common.params import defaults
from elbow_control import references
from elbow_control.trajectory import (MAX_POINTS, WORST_ROD_PER_JOINT_M_RAD, Trajectory,
                                      TrajectoryPoint, TrajectoryRefused, plan, trajectory_params)
from elbow_fk import kinematics

R = math.radians
NOW = 1000.0
LIMIT = defaults(trajectory_params())['trajectory_max_joint_speed_rad_s']
PERIOD = 0.01  # reference_node's publish period
HERE = (0.0, R(45.0))  # the reference now (theta, phi)


def P(theta, phi, t, velocities=None, **kw):
    """A point in JOINT_NAMES order (theta, phi) at t [s]."""
    sec = math.floor(t)
    return TrajectoryPoint((theta, phi), () if velocities is None else velocities,
                           time_from_start=(sec, round((t - sec) * 1e9)), **kw)


def make(points, names=JOINT_NAMES, stamp=(0, 0), now=NOW, reference_at=lambda t: HERE,
         limit=LIMIT):
    return plan(names, points, stamp, now, reference_at, max_speed_rad_s=limit,
                sample_period_s=PERIOD)


def refused(points, **kw) -> TrajectoryRefused:
    with pytest.raises(TrajectoryRefused) as info:
        make(points, **kw)
    return info.value


# ------------------------------------------------------------------------ accepted
def test_linear_trajectory_joins_from_the_current_reference_then_holds():
    traj = make([P(0.2, R(50.0), 1.0), P(0.3, R(50.0), 2.0)])
    assert isinstance(traj, Trajectory) and isinstance(traj, references.Profile)
    assert traj.interpolation == 'linear' and traj.points == 2 and traj.duration == 2.0
    assert traj.start_s == NOW  # stamp 0: start on receipt
    assert traj(0.0) == HERE
    assert traj(0.5) == pytest.approx((0.1, R(47.5)))  # on the join, halfway
    assert traj(1.0) == pytest.approx((0.2, R(50.0)))
    assert traj(1.5) == pytest.approx((0.25, R(50.0)))
    assert traj(2.0) == pytest.approx((0.3, R(50.0))) and traj(60.0) == traj(2.0)  # held
    assert traj(-1.0) == HERE
    assert traj.sample(np.array([0.5, 1.5])).shape == (2, 2)


def test_joint_names_in_any_order():
    swapped = make([P(R(50.0), 0.2, 1.0)], names=(PHI_JOINT, THETA_JOINT))
    assert swapped(1.0) == pytest.approx((0.2, R(50.0)))  # phi was given first


def test_cubic_hermite_meets_positions_and_velocities():
    points = [P(0.1, R(46.0), 1.0, velocities=(0.1, 0.0)), P(0.3, R(48.0), 2.0, velocities=(0.2, 0.05)),
              P(0.4, R(48.0), 3.0, velocities=(0.0, 0.0))]
    traj = make(points)
    assert traj.interpolation == 'cubic Hermite'
    for point in points:
        t = point.time_from_start[0]
        assert traj(t) == pytest.approx(point.positions, abs=1e-12)
        h = 1e-6  # the velocity at the knot, from both sides
        for side in (-1, 1):
            slope = (np.array(traj(t + side * h)) - np.array(traj(t))) / (side * h)
            if not (t == 3 and side == 1):  # after the last point: held
                np.testing.assert_allclose(slope, point.velocities, atol=1e-4)
    assert traj(0.0) == HERE
    slope0 = (np.array(traj(1e-6)) - np.array(HERE)) / 1e-6
    np.testing.assert_allclose(slope0, 0.0, atol=1e-4)  # the join starts at rest


def test_a_first_point_at_zero_where_the_reference_is_needs_no_join():
    traj = make([P(*HERE, 0.0), P(0.1, R(45.0), 1.0)])
    assert list(traj.times) == [0.0, 1.0] and traj(0.5) == pytest.approx((0.05, R(45.0)))
    # within one publish period at the limit of it: taken (that small step is the start)
    make([P(HERE[0] + 0.99 * LIMIT * PERIOD, HERE[1], 0.0)])


def test_a_future_stamp_is_followed_and_the_join_starts_from_the_reference_then():
    seen = []

    def reference_at(t):
        seen.append(t)
        return (0.1, R(30.0))

    traj = make([P(0.2, R(30.0), 1.0)], stamp=(1002, 500_000_000), reference_at=reference_at)
    assert traj.start_s == pytest.approx(1002.5) and seen == [pytest.approx(1002.5)]
    assert traj(0.0) == (0.1, R(30.0))


def test_accelerations_and_effort_are_checked_but_not_used():
    plain = make([P(0.2, R(50.0), 1.0)])
    extra = make([P(0.2, R(50.0), 1.0, accelerations=(0.0, 0.0), effort=(1.0, 2.0))])
    np.testing.assert_array_equal(plain.sample(np.linspace(0, 2, 50)), extra.sample(np.linspace(0, 2, 50)))


def test_the_speed_limit_is_justified_by_the_worst_jacobian():
    geom = kinematics.Geometry.from_yaml()
    theta, phi = np.meshgrid(np.radians(np.arange(-70, 70.01, 0.5)), np.radians(np.arange(0, 90.01, 0.5)))
    worst = np.max(np.abs(kinematics.jacobian(geom, theta.ravel(), phi.ravel())).sum(axis=-1))
    assert worst == pytest.approx(WORST_ROD_PER_JOINT_M_RAD, rel=0.01)
    assert worst * LIMIT < 0.7 * 0.060  # rod speed at the limit: < 70 % of a fully open valve
    spec = {p.name: p for p in trajectory_params()}['trajectory_max_joint_speed_rad_s']
    assert spec.tighten_only and spec.range == (0.01, 1.0)


# ------------------------------------------------------------------------ refused
@pytest.mark.parametrize('names,reason,words', [
    ((THETA_JOINT, 'elbow_flexion'), 'trajectory_unknown_joint',
     ["unknown joint 'elbow_flexion'", f'did you mean {PHI_JOINT}?']),
    ((THETA_JOINT, PHI_JOINT, 'wrist_joint'), 'trajectory_unknown_joint', ["'wrist_joint'"]),
    ((THETA_JOINT,), 'trajectory_joint_names', [f'{PHI_JOINT} is missing']),
    ((THETA_JOINT, THETA_JOINT), 'trajectory_joint_names', ['given twice']),
    ((), 'trajectory_joint_names', ['missing']),
])
def test_joint_names_are_checked(names, reason, words):
    error = refused([TrajectoryPoint((0.0,) * len(names), time_from_start=(1, 0))], names=names)
    assert error.reason == reason
    for word in words:
        assert word in str(error)


@pytest.mark.parametrize('points,reason,words', [
    ([], 'trajectory_empty', ['no points']),
    ([TrajectoryPoint((0.0,), time_from_start=(1, 0))], 'trajectory_malformed', ['1 positions for 2']),
    ([P(0.1, 0.8, 1.0, velocities=(0.0,))], 'trajectory_malformed', ['1 velocities']),
    ([P(0.1, 0.8, 1.0, accelerations=(0.0, 0.0, 0.0))], 'trajectory_malformed', ['3 accelerations']),
    ([P(0.1, 0.8, 1.0, velocities=(0.0, 0.0)), P(0.1, 0.8, 2.0)], 'trajectory_malformed',
     ['point 1', 'some points only']),
    ([TrajectoryPoint((0.1, 0.8), time_from_start=(1, 1_000_000_000))], 'trajectory_malformed',
     ['nanosec 1000000000']),
    ([P(math.nan, 0.8, 1.0)], 'trajectory_non_finite', ['point 0: positions']),
    ([P(0.1, 0.8, 1.0, velocities=(0.0, math.inf))], 'trajectory_non_finite', ['velocities']),
    ([P(0.1, 0.8, 1.0, accelerations=(-math.inf, 0.0))], 'trajectory_non_finite', ['accelerations']),
    ([P(0.1, 0.8, 1.0, effort=(math.nan, 0.0))], 'trajectory_non_finite', ['effort']),
    ([P(0.1, 0.8, 2.0), P(0.1, 0.8, 1.0)], 'trajectory_time_not_increasing', ['point 1', '(2 s)']),
    ([P(0.1, 0.8, 1.0), P(0.1, 0.8, 1.0)], 'trajectory_time_not_increasing', ['point 1']),
    ([TrajectoryPoint((0.1, 0.8), time_from_start=(-1, 0))], 'trajectory_time_not_increasing',
     ['-1 s must be >= 0']),
    ([P(R(75.0), 0.8, 5.0)], 'trajectory_out_of_range',
     [f'point 0 (t = 5 s): {THETA_JOINT} 75.00 deg is outside the joint range [-70.00 deg, 70.00 deg]']),
    ([P(0.0, R(45.0), 1.0), P(0.0, R(-1.0), 10.0)], 'trajectory_out_of_range', [PHI_JOINT, '-1.00 deg']),
    ([P(0.0, R(45.0), 1.0, velocities=(0.0, 0.0)), P(0.0, R(45.0), 2.0, velocities=(0.9, 0.0))],
     'trajectory_too_fast', ['point 1', THETA_JOINT, 'velocity 0.9 rad/s', f'limit {LIMIT:g}']),
    ([P(0.0, R(45.0), 1.0), P(0.8, R(45.0), 2.0)], 'trajectory_too_fast',
     ['between points 0 and 1', '0.8 rad/s']),
    ([P(0.0, R(90.0), 1.0)], 'trajectory_too_fast', ['the join from the current reference',
                                                       PHI_JOINT]),
    ([P(0.05, R(45.0), 0.0)], 'trajectory_too_fast', ['point 0 at t = 0', 'away from the current']),
])
def test_every_refusal_class(points, reason, words):
    error = refused(points)
    assert error.reason == reason, str(error)
    for word in words:
        assert word in str(error), str(error)


def test_hermite_overshoot_out_of_the_range_is_refused():
    """Both points inside, velocities pointing out: the cubic leaves the joint range between."""
    top = R(89.0)
    points = [P(0.0, top, 2.0, velocities=(0.0, 0.6)), P(0.0, top, 3.0, velocities=(0.0, -0.6))]
    error = refused(points, reference_at=lambda t: (0.0, R(80.0)))
    assert error.reason == 'trajectory_out_of_range' and 'the cubic takes' in str(error)
    assert 'between points 0 and 1' in str(error)


def test_hermite_speed_between_points_beyond_the_limit_is_refused():
    """At rest at both points, 0.55 rad in 1 s: a mean speed within the limit, but the cubic
    peaks at 1.5 x 0.55 = 0.825 rad/s halfway (a linear segment would be taken)."""
    make([P(0.0, R(45.0), 1.0), P(0.55, R(45.0), 2.0)])
    points = [P(0.0, R(45.0), 1.0, velocities=(0.0, 0.0)), P(0.55, R(45.0), 2.0, velocities=(0.0, 0.0))]
    error = refused(points)
    assert error.reason == 'trajectory_too_fast' and 'between points 0 and 1' in str(error)
    assert '0.825 rad/s' in str(error)


def test_a_start_stamp_in_the_past_is_refused_and_malformed_stamps_too():
    error = refused([P(0.1, R(45.0), 1.0)], stamp=(999, 990_000_000))
    assert error.reason == 'trajectory_start_in_past' and '10.0 ms in the past' in str(error)
    for stamp in ((1001, 1_000_000_000), (-1, 0)):
        assert refused([P(0.1, R(45.0), 1.0)], stamp=stamp).reason == 'trajectory_malformed'


def test_too_many_points_are_refused():
    points = [P(0.0, R(45.0), 0.01 * (k + 1)) for k in range(MAX_POINTS + 1)]
    assert refused(points).reason == 'trajectory_malformed'


# ------------------------------------------------------------------------ property
step = st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7))  # from the previous point [rad]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(step, st.floats(0.05, 3.0),
                          st.tuples(st.floats(-0.8, 0.8), st.floats(-0.8, 0.8))),
                min_size=1, max_size=6), st.booleans())
def test_whatever_is_accepted_stays_in_range_and_within_the_speed_limit(raw, hermite):
    """Random walks from the current reference, some of them too fast, out of range or
    overshooting: refused, or (about a quarter of them) followed within the limits."""
    t, (theta, phi), points = 0.0, HERE, []
    for (d_theta, d_phi), gap, velocities in raw:
        t += gap
        theta, phi = theta + d_theta, phi + d_phi
        points.append(P(theta, phi, t, velocities=velocities if hermite else None))
    try:
        traj = make(points)
    except TrajectoryRefused:
        return
    ts = np.linspace(0.0, traj.duration + 0.5, 20001)
    q = traj.sample(ts)
    (tlo, thi), (plo, phi_hi) = references.DEFAULT_LIMITS
    assert np.all(q[:, 0] >= tlo - 1e-9) and np.all(q[:, 0] <= thi + 1e-9)
    assert np.all(q[:, 1] >= plo - 1e-9) and np.all(q[:, 1] <= phi_hi + 1e-9)
    speed = np.abs(np.diff(q, axis=0)) / np.diff(ts)[:, None]
    assert np.max(speed) <= LIMIT * (1 + 1e-6)
    for point in points:  # every point is met
        t = point.time_from_start[0] + point.time_from_start[1] * 1e-9
        assert traj(t) == pytest.approx(point.positions, abs=1e-9)
