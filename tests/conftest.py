"""Graph tests: every session on its own ROS domain, localhost discovery, the nodes' DDS
profile (elbow_common.testing.isolate_dds); children inherit all three."""

import pytest

from elbow_common.testing import isolate_dds

isolate_dds()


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
