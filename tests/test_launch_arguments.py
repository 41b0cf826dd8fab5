"""The twins of tests/launch/test_namespace.launch.py and test_refused_configuration.launch.py
through the project's own launcher (``elbow launch``, the pip stack's ``ros2 launch``): a
namespace moves the whole graph; a parameter typo and a bogus profile fail the launch
visibly, with a non-zero status. Real nodes; waits are bounded and judged on the graph."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest
from elbow_msgs.msg import ControllerState, Topics

from elbow_bringup.graph import LOOP_NODE_NAMES, TOPIC_TYPES

ELBOW = [sys.executable, '-m', 'elbow_tools.cli']
NAMESPACE = '/arm1'


@pytest.fixture
def elbow_launch():
    """Start ``elbow launch ARGS`` in the background; every one started is stopped (SIGINT,
    then waited for) after the test."""
    started = []

    def start(*args):
        proc = subprocess.Popen(ELBOW + ['launch', '--no-color', *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


def test_a_namespace_moves_the_whole_graph(elbow_launch, observer):
    proc = elbow_launch('--namespace', NAMESPACE.strip('/'), '--profile', 'constant', '--no-visualize')
    states = []
    observer.node.create_subscription(ControllerState, f'{NAMESPACE}/{Topics.CONTROLLER_STATE}',
                                      states.append, 100)
    observer.wait_until(lambda: any(s.mode == ControllerState.MODE_RUNNING for s in list(states)),
                        90.0, f'the loop closing under {NAMESPACE}',
                        abort=lambda: proc.poll() is not None and f'elbow launch exited {proc.returncode}')
    moved = {(n, NAMESPACE) for n in LOOP_NODE_NAMES}
    # node names come over DDS after the topics: wait for them on the graph, bounded
    nodes = observer.wait_until(lambda: (lambda seen: seen if moved <= seen else None)(
        set(observer.node.get_node_names_and_namespaces())), 30.0, f'every node under {NAMESPACE}')
    assert not {(n, '/') for n in LOOP_NODE_NAMES} & nodes
    topics = dict(observer.node.get_topic_names_and_types())
    # nothing of the graph publishes at the root (this session's observer may subscribe there)
    assert [t for t in TOPIC_TYPES if observer.node.count_publishers(f'/{t}')] == []
    for topic in (Topics.PISTON_LENGTHS, Topics.MEASURED_ANGLES, Topics.REFERENCE_ANGLES,
                  Topics.DUTY_CYCLES, Topics.CONTROLLER_STATE):
        assert topics.get(f'{NAMESPACE}/{topic}') == [TOPIC_TYPES[topic]], topic
    services = {name for name, _ in observer.node.get_service_names_and_types()}
    assert {f'{NAMESPACE}/controller_node/reset', f'{NAMESPACE}/reference_node/start'} <= services
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, out + err


def test_a_parameter_typo_fails_the_launch_naming_it(elbow_launch, tmp_path):
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**/controller_node:\n  ros__parameters:\n    kpp: 5.0\n')
    proc = elbow_launch('--params-file', str(typo), '--no-visualize')
    out, err = proc.communicate(timeout=120)  # ends by itself: the others are stopped
    assert proc.returncode == 1, out + err
    assert (f'controller_node: error: {typo}: controller_node has no parameter kpp '
            '(did you mean kp?)') in out + err
    assert 'Traceback' not in out + err


def test_a_bogus_profile_is_refused_with_the_choices(elbow_launch):
    proc = elbow_launch('--profile', 'bogus')
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and 'started' not in out + err  # before any node
    assert "profile 'bogus'" in err
    for choice in ('trapezoid', 'step', 'sine', 'csv', 'constant'):
        assert choice in err
