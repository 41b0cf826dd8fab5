"""test_elbow_graph.launch.py is a launch_testing file (``launch_test`` on a ROS 2 install, where
launch and launch_ros exist); pytest does not collect it. DDS isolation: elbow_common's
pytest plugin."""

collect_ignore_glob = ['*.launch.py']
