"""fk_node in-process: samples in, poses out, spun once per message."""

import math

from elbow_msgs.msg import ElbowAngles, PistonLengths, Topics
from rclpy.qos import qos_profile_sensor_data

from elbow_common.testing import InProcess
from elbow_common.wire import Encoder, decode
from elbow_fk import kinematics
from elbow_fk.fk_node import FkNode


def test_a_sample_becomes_the_pose_with_the_same_stamp():
    geom = kinematics.Geometry.from_yaml()
    l1, l2 = kinematics.inverse_kinematics_single(geom, 0.3, 0.8)
    with InProcess() as ros:
        node = ros.add(FkNode(context=ros.context))
        probe = ros.probe()
        got = []
        probe.create_subscription(ElbowAngles, Topics.MEASURED_ANGLES, got.append,
                                  qos_profile_sensor_data)
        pub = probe.create_publisher(PistonLengths, Topics.PISTON_LENGTHS, qos_profile_sensor_data)
        ros.spin_until(lambda: pub.get_subscription_count() and node.count_subscribers(
            Topics.MEASURED_ANGLES) >= 1, 'discovery')
        sec, nanosec = divmod(node.clock.stamp_now_ns(), 10**9)
        pub.publish(Encoder('elbow_base').encode(sec, nanosec, l1, l2))
        ros.spin_until(lambda: got, 'a pose')
        out = got[0]
        assert (out.header.stamp.sec, out.header.stamp.nanosec) == (sec, nanosec)
        assert out.header.frame_id == 'elbow_base'
        assert math.isclose(out.theta, 0.3, abs_tol=1e-6) and math.isclose(out.phi, 0.8, abs_tol=1e-6)
