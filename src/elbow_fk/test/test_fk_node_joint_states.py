"""fk_node's joint_states: the URDF's joints for the pose of each sample it publishes, stamp
for stamp with elbow_angles (every sample at joint_state_rate_hz 0, the first of each
1/rate interval of sample stamps otherwise). In-process, spun once per message."""

import math

import pytest
from elbow_msgs.msg import ElbowAngles, PistonLengths, Topics
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from elbow_common.clock import FakeClock
from elbow_common.names import PHI_JOINT, THETA_JOINT
from elbow_common.testing import InProcess
from elbow_common.wire import Encoder
from elbow_fk import kinematics
from elbow_fk.fk_node import FkNode
from elbow_fk.joint_state import JOINT_STATE_NAMES, JointPositions

POSES = [(0.3 - 0.02 * k, 0.8 + 0.01 * k) for k in range(25)]  # 25 samples 1 ms apart


def run(rate_hz: float):
    """(elbow_angles, joint_states) fk_node published for POSES, stamped 1 ms apart."""
    geom = kinematics.Geometry.from_yaml()
    with InProcess(['--ros-args', '-p', f'joint_state_rate_hz:={rate_hz}']) as ros:
        clock = FakeClock(stamp=1_000_000.0)  # stamps judged on it: no wall clock in the test
        node = ros.add(FkNode(context=ros.context, clock=clock))
        probe = ros.probe()
        angles, joints = [], []
        probe.create_subscription(ElbowAngles, Topics.MEASURED_ANGLES, angles.append,
                                  qos_profile_sensor_data)
        probe.create_subscription(JointState, Topics.JOINT_STATES, joints.append, 100)
        pub = probe.create_publisher(PistonLengths, Topics.PISTON_LENGTHS, qos_profile_sensor_data)
        ros.spin_until(lambda: pub.get_subscription_count() and node.count_subscribers(
            Topics.JOINT_STATES) >= 1, 'discovery')
        start = 1_000_000 * 10**9  # on a 10 ms boundary
        encoder = Encoder('elbow_base')
        for k, (theta, phi) in enumerate(POSES):
            l1, l2 = kinematics.inverse_kinematics_single(geom, theta, phi)
            sec, nanosec = divmod(start + k * 10**6, 10**9)
            if k:
                clock.advance(0.001)
            pub.publish(encoder.encode(sec, nanosec, l1, l2))
            ros.spin_until(lambda: len(angles) == k + 1, f'pose {k}')
        # joint_states is reliable: whatever is due has been sent once the last pose came
        ros.spin_until(lambda: len(joints) >= (len(POSES) if rate_hz == 0 else 3), 'joint states')
        return angles, joints, geom


def stamp(msg):
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def test_every_sample_gets_its_joint_state_at_rate_zero():
    angles, joints, geom = run(0.0)
    assert [stamp(j) for j in joints] == [stamp(a) for a in angles]
    for a, j in zip(angles, joints):
        assert j.header.frame_id == 'elbow_base'
        assert list(j.name) == list(JOINT_STATE_NAMES)
        assert j.name[0] == THETA_JOINT and j.name[1] == PHI_JOINT
        assert (j.position[0], j.position[1]) == (a.theta, a.phi)  # the very same numbers
        assert list(j.position) == pytest.approx(list(JointPositions(geom)(a.theta, a.phi)), abs=1e-12)
        assert all(math.isfinite(x) for x in j.position)
    # the prismatic joints are the pistons' elongations l_i: what the sensor measured
    for k, j in enumerate(joints):
        l1, l2 = kinematics.inverse_kinematics_single(geom, *POSES[k])
        assert (j.position[2], j.position[3]) == pytest.approx((l1, l2), abs=1e-6)


def test_at_100_hz_the_first_sample_of_each_10_ms_interval():
    angles, joints, _ = run(100.0)
    # 25 samples from a 10 ms boundary, 1 ms apart: the 1st, 11th and 21st
    assert [stamp(j) for j in joints] == [stamp(angles[k]) for k in (0, 10, 20)]
    for j, k in zip(joints, (0, 10, 20)):
        assert (j.position[0], j.position[1]) == (angles[k].theta, angles[k].phi)
