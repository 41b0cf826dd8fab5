# The launch tests (*.launch.py) run under launch_test on a ROS 2 install, not under pytest.
collect_ignore_glob = ['*.launch.py']
