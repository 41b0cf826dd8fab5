"""Graph tests: every test here is of the graph tier (real processes over DDS) unless it
is a timing threshold (elbow_common.pytest_plugin). DDS isolation comes with the plugin."""

import pytest

# launch_testing files (``launch_test tests/launch/<file>`` with the real ROS 2 tools, where
# launch and launch_ros exist): pytest does not collect them
collect_ignore_glob = ['launch/*.launch.py']


# modules here that start no process (pure formatting and file checks): the default tier
NO_GRAPH = {'test_fault_table.py', 'test_workspace.py'}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if not item.get_closest_marker('timing') and item.path.name not in NO_GRAPH:
            item.add_marker(pytest.mark.graph)


@pytest.fixture(scope='session')
def observer():
    """The test session's Observer (its own context, spun in the background)."""
    from elbow_tools.observer import Observer
    with Observer('elbow_graph_test') as obs:
        yield obs


@pytest.fixture
def launched():
    """A LaunchedGraph that is always stopped (every child ended) after the test."""
    from elbow_tools.launcher import LaunchedGraph
    graph = LaunchedGraph(echo=False)
    yield graph
    graph.stop()


@pytest.fixture(scope='module')
def _module_watch(observer):
    # one set of subscriptions per module: destroying them while the observer spins races
    # rclpy's executor (see harness.Watch)
    from elbow_integration_tests.harness import Watch
    return Watch(observer)


@pytest.fixture
def watch(_module_watch, launched):
    """The graph's topics as recorded by the observer, for one test's graph."""
    _module_watch.reset(launched)
    yield _module_watch
    _module_watch.reset()
