"""launch_testing form of the closed-loop test: the graph of the installed elbow.launch.py
tracks the paper's trapezoids. Its twin through the project's own launcher is the main job's
test (tests/test_system.py); both judge the run with elbow_eval.checks.

    launch_test tests/launch/test_elbow_graph.launch.py [deployment:=container]

The reference is held at its t = 0 pose (reference_start:=on_request) until the controller
tracks and the arm has settled there (half a second of controller_state within 0.5 deg on
both joints: judged on the messages, never a fixed sleep); then /reference_node/start starts the profile, and the
test asserts on the whole of it: tracking, duty cycles, stroke. After shutdown every process
must have exited cleanly. The test picks its own ROS domain, localhost discovery and the
nodes' Fast DDS profile for itself and its children, so it needs nothing exported.
"""

import math
import os
import unittest

from elbow_common.testing import isolate_dds

isolate_dds()  # before rclpy and before launch starts the nodes: they inherit it

import launch  # noqa: E402
import launch.actions  # noqa: E402
import launch.launch_description_sources  # noqa: E402
import launch.substitutions  # noqa: E402
import launch_testing  # noqa: E402
import launch_testing.actions  # noqa: E402
import launch_testing.asserts  # noqa: E402
import pytest  # noqa: E402
from ament_index_python.packages import get_package_share_directory  # noqa: E402
from elbow_msgs.msg import ControllerState  # noqa: E402

from elbow_bringup.graph import DEFAULT_DEPLOYMENT  # noqa: E402
from elbow_control.reference_node import parse_start_message  # noqa: E402
from elbow_eval.checks import check_duty, check_stroke, check_tracking  # noqa: E402
from elbow_eval.metrics import tracking_metrics  # noqa: E402
from elbow_tools.observer import Observer  # noqa: E402

PROFILE_S = 10.0  # the shipped trapezoid: 1 s rest, 1.5 s ramps, 3 s plateau, 3 s rest
RUNNING = ControllerState.MODE_RUNNING
SETTLED_WITHIN_RAD = math.radians(0.5)
SETTLED_FOR_S = 0.5


@pytest.mark.launch_test
def generate_test_description():
    elbow_launch = os.path.join(get_package_share_directory('elbow_bringup'), 'launch',
                                'elbow.launch.py')
    return launch.LaunchDescription([
        launch.actions.DeclareLaunchArgument('deployment', default_value=DEFAULT_DEPLOYMENT),
        launch.actions.IncludeLaunchDescription(
            launch.launch_description_sources.PythonLaunchDescriptionSource(elbow_launch),
            launch_arguments={'use_sim': 'true', 'profile': 'trapezoid',
                              'reference_start': 'on_request',
                              'deployment': launch.substitutions.LaunchConfiguration('deployment'),
                              }.items()),
        launch_testing.actions.ReadyToTest(),
    ])


def stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def settled(states: list) -> bool:
    """The last SETTLED_FOR_S of controller_state (at 100 Hz) is RUNNING and within
    SETTLED_WITHIN_RAD of the reference on both joints."""
    recent = states[-200:]
    if not recent or recent[-1].mode != RUNNING:
        return False
    end = stamp_s(recent[-1].header)
    window = [s for s in recent if stamp_s(s.header) >= end - SETTLED_FOR_S]
    return len(window) >= 0.8 * SETTLED_FOR_S * 100 and all(
        s.mode == RUNNING and abs(s.reference_theta - s.measured_theta) < SETTLED_WITHIN_RAD
        and abs(s.reference_phi - s.measured_phi) < SETTLED_WITHIN_RAD for s in window)


class TestClosedLoop(unittest.TestCase):

    def test_tracks_the_trapezoids(self):
        with Observer('elbow_launch_test', rosout=False) as obs:
            states = []
            obs.node.create_subscription(ControllerState, 'controller_state', states.append, 1000)
            obs.wait_until(lambda: settled(list(states)), 90.0,
                           "the arm settled at the profile's t = 0 pose")
            t_start = parse_start_message(obs.call_trigger('/reference_node/start').message)
            obs.wait_until(lambda: states and stamp_s(states[-1].header) >= t_start + PROFILE_S + 1.0,
                           60.0 + PROFILE_S, 'the whole profile')
        run = [s for s in list(states) if s.mode == RUNNING and stamp_s(s.header) >= t_start]
        self.assertGreater(len(run), 0.5 * PROFILE_S * 100)  # controller_state at 100 Hz
        t = [stamp_s(s.header) - t_start for s in run]
        metrics = tracking_metrics(t, [(s.reference_theta, s.reference_phi) for s in run],
                                   [(s.measured_theta, s.measured_phi) for s in run],
                                   [tuple(s.duty) for s in run])
        self.assertEqual(check_tracking(metrics), [])
        self.assertEqual(check_duty([tuple(s.duty) for s in states]), [])
        self.assertEqual(check_stroke([tuple(s.measured_length) for s in run]), [])


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):

    def test_every_process_exited_cleanly(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info, allowable_exit_codes=[0])
