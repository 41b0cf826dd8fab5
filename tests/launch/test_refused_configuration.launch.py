"""launch_testing: a launch that cannot run fails visibly. Two real ``ros2 launch`` runs of
elbow.launch.py, each judged on its exit status and its output:

* ``params_file:=`` a file with a typo (``kpp``): controller_node refuses to start with one
  line naming the parameter, the file and the close match, and ``ros2 launch`` exits 1
  (launch itself never reads exit statuses: elbow.launch.py's OnProcessExit handler raises);
* ``profile:=bogus``: launch refuses the argument, naming the choices, and exits non-zero
  before any node starts.

    launch_test tests/launch/test_refused_configuration.launch.py

Its twin through the project's own launcher: tests/test_launch_arguments.py. keep_alive: the
outer launch must not end when the ``ros2 launch`` runs do, before the test has seen them.
"""

import os
import re
import shutil
import tempfile
import unittest

from elbow_common.testing import isolate_dds

isolate_dds()  # before rclpy and before launch starts the nodes: they inherit it

import launch  # noqa: E402
import launch.actions  # noqa: E402
import launch_testing  # noqa: E402
import launch_testing.actions  # noqa: E402
import launch_testing.markers  # noqa: E402
import pytest  # noqa: E402

from elbow_bringup.graph import elbow_graph, process_of  # noqa: E402

_WORK = tempfile.TemporaryDirectory(prefix='elbow_refused_')  # removed at exit
TYPO_FILE = os.path.join(_WORK.name, 'typo.yaml')
with open(TYPO_FILE, 'w') as f:
    f.write('/**/controller_node:\n  ros__parameters:\n    kpp: 5.0\n')

ROS2 = shutil.which('ros2') or 'ros2'
typo_launch = launch.actions.ExecuteProcess(
    cmd=[ROS2, 'launch', 'elbow_bringup', 'elbow.launch.py', f'params_file:={TYPO_FILE}',
         'visualize:=false'],
    name='launch_with_typo', output='screen')
bogus_launch = launch.actions.ExecuteProcess(
    cmd=[ROS2, 'launch', 'elbow_bringup', 'elbow.launch.py', 'profile:=bogus'],
    name='launch_with_bogus_profile', output='screen')


@pytest.mark.launch_test
@launch_testing.markers.keep_alive
def generate_test_description():
    return launch.LaunchDescription([typo_launch, bogus_launch,
                                     launch_testing.actions.ReadyToTest()])


class TestBothEnd(unittest.TestCase):

    def test_both_launches_end_by_themselves(self, proc_info):
        for action in (typo_launch, bogus_launch):
            proc_info.assertWaitForShutdown(process=action, timeout=120)


def output_of(proc_output, action) -> str:
    return ''.join(io.text.decode(errors='replace') for io in proc_output[action])


@launch_testing.post_shutdown_test()
class TestFailure(unittest.TestCase):

    def test_a_typo_fails_the_launch_naming_parameter_file_and_match(self, proc_info, proc_output):
        self.assertEqual(proc_info[typo_launch].returncode, 1)
        text = output_of(proc_output, typo_launch)
        self.assertIn(f'controller_node: error: {TYPO_FILE}: controller_node has no parameter kpp '
                      '(did you mean kp?)', text)
        # the handler's line names the process that holds controller_node (the launch file's
        # default deployment: a container)
        holder = process_of(elbow_graph(visualize=False), 'controller_node')
        self.assertRegex(text, rf'{holder}-\d+ exited with status 2')

    def test_a_bogus_profile_is_refused_with_the_choices(self, proc_info, proc_output):
        self.assertNotEqual(proc_info[bogus_launch].returncode, 0)
        text = output_of(proc_output, bogus_launch)
        self.assertIn('bogus', text)
        for choice in ('trapezoid', 'step', 'sine', 'csv', 'constant'):
            self.assertIn(choice, text)
        self.assertNotIn('process started', text)  # refused before any node ran
