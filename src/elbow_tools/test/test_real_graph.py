"""The installed graph comes up and stops cleanly in every deployment: each process starts,
every topic connects, SIGINT stops all of them with status 0 (the plant closes its valves
on the way). Real nodes; bounded waits on the graph, no timing judged."""

import pytest

from elbow_bringup.graph import DEPLOYMENTS, elbow_graph
from elbow_tools.launcher import LaunchedGraph
from elbow_tools.observer import Observer

pytestmark = pytest.mark.graph  # real node processes over DDS


@pytest.mark.parametrize('deployment', DEPLOYMENTS)
def test_real_graph_comes_up_and_stops_cleanly(deployment):
    specs = elbow_graph(deployment=deployment)
    needed = {}
    for spec in specs:
        for topic in spec.publishes:
            needed['/' + topic] = (1, needed.get('/' + topic, (0, 0))[1])
        for topic in spec.subscribes:
            needed['/' + topic] = (needed.get('/' + topic, (0, 0))[0], 1)
    with Observer('graph_test', diagnostics=False) as obs, LaunchedGraph(echo=False) as g:
        g.start(specs)
        obs.wait_for_topics(needed, timeout=120, abort=lambda: (
            f'exited early: { {n: g.logs(n)[-3:] for n in g.early_exits} }' if g.early_exits else None))
        codes = g.stop()
    assert codes == {s.name: 0 for s in specs}, {n: g.logs(n)[-3:] for n in codes}
