"""A JointTrajectory from another process, in the closed loop (issue 14): refused ones never
move the arm and are counted on /diagnostics; an accepted one is tracked, its last point
reached and held. Real nodes over DDS; bounded waits, judged on stamps and values."""

from __future__ import annotations

import math
import time

import pytest
from builtin_interfaces.msg import Duration
from elbow_msgs.msg import ControllerState, Topics
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from elbow_bringup.graph import elbow_graph
from elbow_common.names import JOINT_NAMES, PHI_JOINT, THETA_JOINT
from elbow_integration_tests import harness as fh

START = (0.0, math.radians(45.0))  # the constant profile's pose, where the plant starts
GOAL = (math.radians(20.0), math.radians(60.0))
TRACKING_MAX_DEG = 1.0  # during the 2 s move: about 4x the RMS seen (0.2-0.3 deg)
HELD_WITHIN_DEG = 0.1  # at the goal, settled (steady-state errors here are ~0.01 deg)
STILL_WITHIN_DEG = 0.25  # at rest while refused ones come: measured theta's noise is ~0.05 deg rms


def trajectory(points, names=JOINT_NAMES) -> JointTrajectory:
    msg = JointTrajectory(joint_names=list(names))  # header.stamp 0: start on receipt
    for t, positions in points:
        sec, nanosec = divmod(round(t * 1e9), 10**9)
        msg.points.append(JointTrajectoryPoint(positions=list(positions),
                                               time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return msg


def error_deg(state: ControllerState) -> float:
    return math.degrees(max(abs(state.reference_theta - state.measured_theta),
                            abs(state.reference_phi - state.measured_phi)))


@pytest.fixture
def arm(launched, watch, observer):
    specs = fh.bring_up(launched, watch, elbow_graph(profile='constant', visualize=False, parameters={
        fh.PLANT: {'initial_phi_rad': START[1]}, fh.CONTROLLER: {'state_rate_hz': 0.0}}))
    publisher = observer.node.create_publisher(JointTrajectory, '/reference_node/joint_trajectory', 10)
    observer.wait_until(lambda: publisher.get_subscription_count() >= 1, 30.0,
                        'reference_node subscribed to joint_trajectory')
    yield specs, publisher
    observer.node.destroy_publisher(publisher)


def test_refused_trajectories_never_move_the_arm_and_are_counted(arm, watch):
    _, publisher = arm
    refused = {
        'trajectory_unknown_joint': trajectory([(1.0, GOAL)], names=(THETA_JOINT, 'wrist_joint')),
        'trajectory_out_of_range': trajectory([(1.0, (0.0, math.radians(120.0)))]),
        'trajectory_non_finite': trajectory([(1.0, (math.nan, GOAL[1]))]),
        'trajectory_time_not_increasing': trajectory([(1.0, GOAL), (0.5, START)]),
        'trajectory_too_fast': trajectory([(0.1, GOAL)]),  # 20 deg in 0.1 s: 3.5 rad/s
    }
    since = time.time()
    for msg in refused.values():
        publisher.publish(msg)
    found = watch.wait_diag('reference_node', since, lambda s: all(
        int(fh.diag_values(s).get(f'rejected_{reason}', 0)) >= 1 for reason in refused), 10.0,
        'every refusal counted')
    values = fh.diag_values(found[1])
    assert int(values['rejected_total']) >= len(refused), values
    # a second of the loop after the refusals (by the samples' stamps: a loaded watcher
    # takes them late), for a wrongly accepted trajectory to move the arm, if one was
    watch.wait(lambda: any(fh.stamp_s(m.header) >= since + 1.0 for m in watch.states_since(since)),
               15.0, 'controller_state of the second after the refusals')
    states = [m for m in watch.states_since(since) if m.mode == fh.RUNNING]
    # the second after the refusals judged throughout (every 0.2 s of it seen), at any rate
    assert not fh.unseen_stretches([fh.stamp_s(s.header) for s in states], since, since + 1.0, 5)
    for s in states:
        assert (s.reference_theta, s.reference_phi) == pytest.approx(START, abs=1e-12)
        assert math.degrees(abs(s.measured_phi - START[1])) < STILL_WITHIN_DEG
        assert math.degrees(abs(s.measured_theta - START[0])) < STILL_WITHIN_DEG


def test_a_trajectory_from_another_process_is_tracked_and_held(arm, watch):
    _, publisher = arm
    since = time.time()
    mid = ((START[0] + GOAL[0]) / 2, (START[1] + GOAL[1]) / 2)
    publisher.publish(trajectory([(1.0, mid), (2.0, GOAL)]))
    watch.wait_diag('reference_node', since, lambda s: 'trajectory accepted' in s.message, 10.0,
                    'the trajectory accepted')
    reached = watch.wait(lambda: next((m for m in watch.states_since(since)
                                       if (m.reference_theta, m.reference_phi) == pytest.approx(GOAL)),
                                      None), 15.0, 'the reference at the goal')
    end = fh.stamp_s(reached.header)
    moving = [m for m in watch.states_since(since) if m.mode == fh.RUNNING
              and fh.stamp_s(m.header) <= end and (m.reference_theta, m.reference_phi) != START]
    # the 2 s move judged throughout (every 0.2 s of it seen), not a count of samples: how
    # many arrive is the loop's rate and the observer's, on a loaded machine 954 in 2 s
    assert not fh.unseen_stretches([fh.stamp_s(m.header) for m in moving], end - 2.0, end, 10)
    assert max(error_deg(m) for m in moving) < TRACKING_MAX_DEG
    # then held at the goal: settled within HELD_WITHIN_DEG
    watch.wait(lambda: (lambda late: len(late) > 400 and all(
        error_deg(m) < HELD_WITHIN_DEG for m in late[-400:]))(
        [m for m in watch.states_since(since) if fh.stamp_s(m.header) > end + 1.0]), 15.0,
        'the arm settled at the goal')
    last = watch.states_since(since)[-1]
    assert math.degrees(abs(last.measured_theta - GOAL[0])) < HELD_WITHIN_DEG
    assert math.degrees(abs(last.measured_phi - GOAL[1])) < HELD_WITHIN_DEG
    assert not watch.out_of_bounds()
