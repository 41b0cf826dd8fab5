"""Test session of elbow_tools: its own ROS domain, localhost discovery and the nodes' DDS
profile (subprocesses inherit all three)."""

import pytest

from elbow_common.testing import isolate_dds

isolate_dds()


@pytest.fixture
def launched():
    """A LaunchedGraph (not echoing) that is always stopped after the test."""
    from elbow_tools.launcher import LaunchedGraph
    graph = LaunchedGraph(echo=False)
    yield graph
    graph.stop()
