"""Test-session isolation for everything that touches DDS.

Each pytest session picks its own ROS_DOMAIN_ID (from its process id, so two runs on
one machine differ) and keeps discovery on this host. Subprocesses inherit both.
"""

import os

import pytest

# launch_testing files run with `launch_test` on a ROS 2 distribution install; their
# checks run here through tests/test_system.py.
collect_ignore_glob = ['launch/*.launch.py']


def _pick_domain_id() -> int:
    # Domains 1..100 keep Fast DDS's port formula inside the valid range; 0 is the
    # default a user's own shell is most likely on, so never use it here.
    return 1 + os.getpid() % 100


os.environ['ROS_DOMAIN_ID'] = os.environ.get('ELBOW_TEST_DOMAIN_ID', str(_pick_domain_id()))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
# The test process watches the graph with the nodes' own participant profile (2 s lease,
# user data over UDP only; node_tools.run's file): with Fast DDS's defaults its
# participant keeps a killed node's endpoints for 20 s, and a node stopped while holding
# its shared-memory port's lock blocks the watcher's own sends to it.
_profile = os.path.join(os.path.dirname(__file__), os.pardir, 'src', 'elbow_fk', 'elbow_fk', 'data',
                        'fastdds_profile.xml')
os.environ.setdefault('FASTDDS_DEFAULT_PROFILES_FILE', os.path.abspath(_profile))


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    return int(os.environ['ROS_DOMAIN_ID'])


@pytest.fixture(scope='session')
def ros_node():
    """An rclpy node of the test process, spun on a background thread for the session.

    Tests create their subscriptions/clients on it and watch the graph through it;
    they must destroy what they create.
    """
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init()
    node = rclpy.create_node('elbow_test_observer')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    yield node
    executor.shutdown(timeout_sec=2.0)
    node.destroy_node()
    rclpy.try_shutdown()


@pytest.fixture
def launched():
    """A LaunchedGraph that is always stopped (every child ended) after the test."""
    from elbow_control.launcher import LaunchedGraph

    graph = LaunchedGraph(echo=False)
    yield graph
    graph.stop()
