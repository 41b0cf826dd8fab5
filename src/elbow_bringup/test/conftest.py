"""Test session of elbow_bringup: its own ROS domain and localhost discovery (nothing here
joins the graph, but every package's session is isolated the same way).

test_elbow_graph.launch.py is a launch_testing file (``launch_test`` on a ROS 2
distribution install, where launch and launch_ros exist); pytest does not collect it."""

from elbow_common.testing import isolate_dds

isolate_dds()

collect_ignore_glob = ['*.launch.py']
