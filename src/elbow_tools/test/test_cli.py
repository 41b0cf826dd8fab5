"""``elbow topic echo/list/hz`` and ``elbow record`` against a fake talker (its own process),
the message text, and the DDS profile every elbow tool joins with. Behaviour only: what
the tools print and record, never a rate or a delay."""

from __future__ import annotations

import math
import os
import re
import sys

import pytest

from elbow_common.testing import dds_receive_threads
from elbow_tools.cli import format_message, parse_set_options, rate_statistics
from elbow_tools.launcher import LaunchedGraph
from process_helpers import ELBOW, FIXTURES


def test_set_options_parse():
    assert parse_set_options(['controller_node.kp=2', 'controller_node.antiwindup=none',
                              'fk_node.refinement_steps=1', 'reference_node.csv_file=a=b.csv']) == {
        'controller_node': {'kp': 2, 'antiwindup': 'none'}, 'fk_node': {'refinement_steps': 1},
        'reference_node': {'csv_file': 'a=b.csv'}}
    for bad in ('kp=2', 'controller_node.kp', '.kp=1', 'controller_node.=1'):
        with pytest.raises(ValueError, match='NODE.PARAM=VALUE'):
            parse_set_options([bad])


def test_format_message_units_and_constants():
    from elbow_msgs.msg import ControllerState, ElbowAngles
    text = format_message(ElbowAngles(theta=0.6981317007977318, phi=0.0))
    assert 'theta: 0.6981 rad  (40.00 deg)\n' in text and 'phi: 0.0000 rad  (0.00 deg)\n' in text
    state = ControllerState(mode=ControllerState.MODE_RUNNING)
    state.error[:] = [0.001, -0.002]
    state.saturated[:] = [True, False]
    text = format_message(state)
    assert 'mode: 1  (MODE_RUNNING)\n' in text
    assert 'error: [0.001000, -0.002000] m  ([1.000, -2.000] mm)\n' in text
    assert 'p_term: [0.0, 0.0]\n' in text and 'saturated: [true, false]\n' in text
    assert 'deg' not in format_message(ElbowAngles(theta=1.0), units=False)


def test_rate_statistics():
    stats = rate_statistics([0.0, 0.1, 0.2, 0.4])
    assert stats['n'] == 3 and math.isclose(stats['rate'], 7.5) and math.isclose(stats['max'], 0.2)
    assert math.isclose(stats['min'], 0.1) and rate_statistics([1.0]) is None


@pytest.mark.graph
def test_topic_echo_list_hz_record(tmp_path):
    from elbow_tools.recorder import read_mcap
    out = tmp_path / 'cli.mcap'
    with LaunchedGraph(echo=False) as g:
        g.start_process('talker', [sys.executable, str(FIXTURES / 'fake_talker.py'), '--ros-args',
                                   '-p', 'l1:=0.0123', '-p', 'l2:=0.04', '-p', 'rate_hz:=50.0'])
        g.wait_for_log('talker', 'talker: publishing', timeout=60)
        # the tools run side by side (each needs its own discovery); the bounds are generous:
        # they only end a hang, nothing is judged against them
        g.start_process('echo', ELBOW + ['topic', 'echo', 'piston_lengths', '--once', '--timeout', '60'])
        g.start_process('list', ELBOW + ['topic', 'list', '--wait', '15'])
        g.start_process('hz', ELBOW + ['topic', 'hz', '/piston_lengths', '--duration', '6',
                                       '--timeout', '60'])
        g.start_process('record', ELBOW + ['record', str(out), 'piston_lengths', '--duration', '15'])
        for name in ('echo', 'list', 'hz', 'record'):
            assert g.wait_exit(name, 120) == 0, (name, g.logs(name))
        echo = g.logs('echo')
    text = '\n'.join(echo)
    assert 'header:' in echo and '  stamp:' in echo and "  frame_id: 'fake'" in echo
    assert re.search(r'^    sec: \d+$', text, re.M) and re.search(r'^    nanosec: \d+$', text, re.M)
    assert 'l1: 0.012300 m  (12.300 mm)' in echo and 'l2: 0.040000 m  (40.000 mm)' in echo
    assert echo[-1] == '---' and echo.count('---') == 1
    assert any(re.match(r'^/piston_lengths +\[elbow_msgs/msg/PistonLengths\] +1 pub', line)
               for line in g.logs('list')), g.logs('list')
    rates = [float(m.group(1)) for line in g.logs('hz') for m in [re.match(r'average rate: ([\d.]+)', line)]
             if m]
    assert rates and all(r > 0 and math.isfinite(r) for r in rates), g.logs('hz')
    recorded = read_mcap(out)['/piston_lengths']
    assert recorded and all((m.l1, m.l2) == (0.0123, 0.04) for _, m in recorded)
    assert any(line == f'/piston_lengths: {len(recorded)} message(s)' for line in g.logs('record'))


@pytest.mark.graph
def test_echo_of_a_topic_that_never_comes_fails_in_one_line(launched):
    launched.start_process('echo', ELBOW + ['topic', 'echo', 'no_such_topic', '--timeout', '3'])
    assert launched.wait_exit('echo', 120) == 1
    assert launched.logs('echo')[-1] == 'elbow: error: /no_such_topic did not appear within 3 s'


@pytest.mark.graph
def test_cli_tools_join_with_the_nodes_dds_profile(monkeypatch):
    """`elbow` tools set the nodes' Fast DDS profile for themselves (use_dds_profile), so
    they offer no shared-memory port a node would write into: stopped there (Ctrl-Z on an
    echo), such a reader could block a node's publish() (docs/safety.md, Faults)."""
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)
    with LaunchedGraph(echo=False, env=dict(os.environ)) as g:
        g.start_process('echo', ELBOW + ['topic', 'echo', 'no_such_topic', '--timeout', '120'])
        g.wait_for_log('echo', 'waiting for /no_such_topic to appear', timeout=120)  # its node exists
        threads = dds_receive_threads(g.process('echo').pid)
    assert any(n.startswith('dds.udp.') for n in threads), threads
    assert not any(n.startswith('dds.shm.') for n in threads), threads
