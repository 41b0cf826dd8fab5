"""launch_testing form of the closed-loop system test.

Run on a ROS 2 distribution install, after `colcon build`:

    launch_test tests/launch/test_elbow_graph.launch.py

It brings the graph up with the installed elbow.launch.py, restarts the reference
profile once the loop runs, asserts tracking, duty bounds, stroke and topic rates
while it runs, and clean exit codes after shutdown. The checks are the ones
tests/test_system.py runs in CI through the project's own launcher
(tests/system_checks.py).
"""

import os
import sys
import threading
import time
import unittest

import launch
import launch.actions
import launch.launch_description_sources
import launch_testing
import launch_testing.actions
import launch_testing.asserts
import numpy as np
import pytest
import rclpy
from ament_index_python.packages import get_package_share_directory
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from system_checks import check_duty, check_stroke, check_tracking  # noqa: E402

from elbow_control.graph_probe import call_trigger  # noqa: E402
from elbow_control.metrics import tracking_metrics  # noqa: E402
from elbow_control.reference_node import parse_start_message  # noqa: E402
from elbow_msgs.msg import ControllerState, DutyCycles, PistonLengths  # noqa: E402

PROFILE_S = 10.0  # the default trapezoid (reference.yaml)


@pytest.mark.launch_test
def generate_test_description():
    elbow_launch = os.path.join(get_package_share_directory('elbow_control'), 'launch',
                                'elbow.launch.py')
    return launch.LaunchDescription([
        launch.actions.IncludeLaunchDescription(
            launch.launch_description_sources.PythonLaunchDescriptionSource(elbow_launch),
            launch_arguments={'use_sim': 'true', 'profile': 'trapezoid'}.items()),
        launch_testing.actions.ReadyToTest(),
    ])


class TestClosedLoop(unittest.TestCase):

    @classmethod
    def setUpClass(cls):
        rclpy.init()
        cls.node = rclpy.create_node('elbow_launch_test')
        cls.executor = SingleThreadedExecutor()
        cls.executor.add_node(cls.node)
        cls.states, cls.duties, cls.lengths = [], [], []
        cls.node.create_subscription(ControllerState, 'controller_state', cls.states.append, 100)
        cls.node.create_subscription(DutyCycles, 'duty_cycles', cls.duties.append, qos_profile_sensor_data)
        cls.node.create_subscription(PistonLengths, 'piston_lengths', cls.lengths.append,
                                     qos_profile_sensor_data)
        threading.Thread(target=cls.executor.spin, daemon=True).start()

    @classmethod
    def tearDownClass(cls):
        cls.executor.shutdown()
        cls.node.destroy_node()
        rclpy.shutdown()

    def test_tracks_the_trapezoids(self):
        deadline = time.monotonic() + 30.0
        while not any(s.mode == ControllerState.MODE_RUNNING for s in self.states):
            self.assertLess(time.monotonic(), deadline, 'the controller never started tracking')
            time.sleep(0.05)
        t_start = parse_start_message(call_trigger(self.node, '/reference_node/start').message)
        time.sleep(PROFILE_S + 2.0)
        running = [s for s in list(self.states) if s.mode == ControllerState.MODE_RUNNING
                   and s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 >= t_start]
        t = np.array([s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in running])
        metrics = tracking_metrics(
            t - t_start, [(s.reference_theta, s.reference_phi) for s in running],
            [(s.measured_theta, s.measured_phi) for s in running], [tuple(s.duty) for s in running])
        self.assertEqual(check_tracking(metrics), [])
        self.assertEqual(check_duty([(d.f1, d.f2) for d in list(self.duties)]), [])
        self.assertEqual(check_stroke([(m.l1, m.l2) for m in list(self.lengths)]), [])
        # topic rates: one sensor sample and one command per millisecond (within 50 %)
        self.assertGreater(len(running) / (t[-1] - t[0]), 500.0)


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):

    def test_exit_codes(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info, allowable_exit_codes=[0])
