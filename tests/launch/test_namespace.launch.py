"""launch_testing: ``namespace:=arm1`` moves the whole graph. Every node, topic and service of
elbow.launch.py lives under /arm1, the loop closes there, and nothing of it is left at the
root (a second arm could run beside it).

    launch_test tests/launch/test_namespace.launch.py [deployment:=container]

Its twin through the project's own launcher: tests/test_launch_arguments.py. The test picks
its own ROS domain, localhost discovery and the nodes' Fast DDS profile, so it needs nothing
exported.
"""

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
from elbow_msgs.msg import ControllerState, Topics  # noqa: E402

from elbow_bringup.graph import DEFAULT_DEPLOYMENT, LOOP_NODE_NAMES, TOPIC_TYPES  # noqa: E402
from elbow_tools.observer import Observer  # noqa: E402

NAMESPACE = '/arm1'


@pytest.mark.launch_test
def generate_test_description():
    elbow_launch = os.path.join(get_package_share_directory('elbow_bringup'), 'launch',
                                'elbow.launch.py')
    return launch.LaunchDescription([
        launch.actions.DeclareLaunchArgument('deployment', default_value=DEFAULT_DEPLOYMENT),
        launch.actions.IncludeLaunchDescription(
            launch.launch_description_sources.PythonLaunchDescriptionSource(elbow_launch),
            launch_arguments={'namespace': NAMESPACE.strip('/'), 'profile': 'constant',
                              'visualize': 'false',
                              'deployment': launch.substitutions.LaunchConfiguration('deployment'),
                              }.items()),
        launch_testing.actions.ReadyToTest(),
    ])


class TestNamespace(unittest.TestCase):

    def test_the_whole_graph_moves(self):
        with Observer('elbow_namespace_test', rosout=False) as obs:
            states = []
            obs.node.create_subscription(ControllerState, f'{NAMESPACE}/{Topics.CONTROLLER_STATE}',
                                         states.append, 100)
            obs.wait_until(lambda: any(s.mode == ControllerState.MODE_RUNNING for s in list(states)),
                           90.0, f'the loop closing under {NAMESPACE}')
            moved = {(n, NAMESPACE) for n in LOOP_NODE_NAMES}
            # node names come over DDS after the topics: wait for them on the graph, bounded
            nodes = obs.wait_until(lambda: (lambda seen: seen if moved <= seen else None)(
                set(obs.node.get_node_names_and_namespaces())), 30.0, f'every node under {NAMESPACE}')
            for name in LOOP_NODE_NAMES:
                self.assertNotIn((name, '/'), nodes)
            topics = dict(obs.node.get_topic_names_and_types())
            # nothing of the graph publishes at the root
            self.assertEqual([t for t in TOPIC_TYPES if obs.node.count_publishers(f'/{t}')], [])
            for topic in (Topics.PISTON_LENGTHS, Topics.MEASURED_ANGLES, Topics.REFERENCE_ANGLES,
                          Topics.DUTY_CYCLES, Topics.CONTROLLER_STATE):
                self.assertEqual(topics.get(f'{NAMESPACE}/{topic}'), [TOPIC_TYPES[topic]])
            services = {name for name, _ in obs.node.get_service_names_and_types()}
            self.assertIn(f'{NAMESPACE}/controller_node/reset', services)
            self.assertIn(f'{NAMESPACE}/reference_node/start', services)


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):

    def test_every_process_exited_cleanly(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info, allowable_exit_codes=[0])
