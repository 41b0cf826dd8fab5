"""The one main loop: start-up problems end the process with one line and status 2; SIGINT
ends it with status 0 after each node's close()."""

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).with_name('probe_node.py')
ROS_LOG = re.compile(r'^\[(DEBUG|INFO|WARN|ERROR|FATAL)\] \[\d+\.\d+\] ')


def run_probe(*ros_args, timeout=60):
    return subprocess.run([sys.executable, str(PROBE), '--ros-args', *ros_args],
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def one_clear_line(proc, *words):
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr and len(lines) == 1, proc.stderr
    assert lines[0].startswith('fk_node: error: ') and not ROS_LOG.match(lines[0]), lines[0]
    for word in words:
        assert word in lines[0], (word, lines[0])


def test_a_typo_on_the_command_line(tmp_path):
    one_clear_line(run_probe('-p', 'gian:=2.0'), 'has no parameter gian', 'did you mean gain?')


def test_a_section_for_no_node_of_the_graph(tmp_path):
    path = tmp_path / 'typo.yaml'
    path.write_text('controler_node:\n  ros__parameters:\n    kp: 5.0\n')
    one_clear_line(run_probe('--params-file', str(path)), str(path), "'controler_node'",
                   'did you mean controller_node?')


@pytest.mark.parametrize('content, words', [(None, 'cannot read'), ('a: [1\n', 'not valid YAML')])
def test_unreadable_parameter_files(tmp_path, content, words):
    path = tmp_path / 'p.yaml'
    if content is not None:
        path.write_text(content)
    one_clear_line(run_probe('--params-file', str(path)), str(path), words)


def test_sigint_ends_cleanly_after_close():
    proc = subprocess.Popen([sys.executable, str(PROBE)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        for line in proc.stderr:
            if 'probe up' in line:
                break
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert 'probe closing' in out


def test_a_teardown_that_sticks_prints_the_stacks_and_exits_1():
    """close() hangs for 600 s: the shutdown watchdog (SHUTDOWN_WATCHDOG_S, 3 s) ends the
    process with status 1 and every thread's stack on stderr, the stuck call in it."""
    proc = subprocess.Popen([sys.executable, str(PROBE)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL,
                            env={**os.environ, 'PROBE_CLOSE_HANG_S': '600'})
    try:
        for line in proc.stderr:
            if 'probe up' in line:
                break
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)  # the watchdog, long before the hang ends
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert 'probe closing' in out
    assert 'Timeout' in err and 'in close' in err, err


def test_a_section_for_the_node_under_its_own_name_is_fine(tmp_path):
    """A driver of the user's own (any name) may have its section in a shared file."""
    path = tmp_path / 'mine.yaml'
    path.write_text('/**/arm_driver:\n  ros__parameters:\n    gain: 2.0\n'
                    '/**/fk_node:\n  ros__parameters:\n    count: 4\n')
    proc = subprocess.Popen([sys.executable, str(PROBE), '--ros-args', '-r', '__node:=arm_driver',
                             '--params-file', str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        line = ''
        for line in proc.stderr:
            if 'probe up' in line or 'error' in line:
                break
        assert 'probe up: gain=2.0 count=3' in line, line
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)


@pytest.mark.parametrize('pacing, rclpy_timers', [(None, 0), ('ros_timer', 1)])
def test_the_main_loop_runs_the_nodes_timers_itself_unless_told_not_to(pacing, rclpy_timers):
    args = ['--ros-args', '-p', f'timer_pacing:={pacing}'] if pacing else []
    proc = subprocess.Popen([sys.executable, str(PROBE), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    seen = {}
    try:  # read both lines through the same buffered pipe (communicate() would skip its buffer)
        for line in proc.stdout:
            key, _, value = line.strip().rpartition(' ')
            seen[key] = value
            if key == 'probe frozen objects':
                break
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert seen.get('probe tick 3: rclpy timers') == str(rclpy_timers), (seen, err)
    assert proc.returncode == 0, err
    # the start-up heap is frozen: a full collection no longer stalls the loop for 40 ms
    assert int(seen['probe frozen objects']) > 10_000, seen


def test_a_node_on_sim_time_keeps_rclpy_timers_and_a_taken_timer_follows_its_period():
    from elbow_common.node_main import ElbowNode, take_over_timers
    from elbow_common.testing import InProcess
    from rclpy.parameter import Parameter

    with InProcess() as ros:
        sim = ElbowNode('sim_timed', [], standalone=False, context=ros.context,
                        parameter_overrides=[Parameter('use_sim_time', value=True)])
        sim.create_timer(0.01, lambda: None)
        assert take_over_timers([sim], 'main_loop') == [] and len(list(sim.timers)) == 1
        wall = ElbowNode('wall_timed', [], standalone=False, context=ros.context)
        timer = wall.create_timer(0.01, lambda: None)
        assert take_over_timers([wall], 'ros_timer') == [] and len(list(wall.timers)) == 1
        (pacer,) = take_over_timers([wall], 'main_loop')
        assert list(wall.timers) == [] and pacer.period_s == pytest.approx(0.01)
        timer.timer_period_ns = 20_000_000  # what controller_node does when its timeout changes
        assert pacer.period_s == pytest.approx(0.02) and timer.timer_period_ns == 20_000_000
        for node in (sim, wall):
            node.destroy_node()


def test_the_loop_cycle_is_the_timer_marked_so_once_the_main_loop_paces_it():
    from elbow_common.node_main import ElbowNode, loop_cycle, take_over_timers
    from elbow_common.testing import InProcess

    with InProcess() as ros:
        driver = ElbowNode('cycle_timed', [], standalone=False, context=ros.context)
        other = ElbowNode('slow_timed', [], standalone=False, context=ros.context)
        other.create_timer(0.0005, lambda: None)  # faster, but not the loop's clock
        tick = driver.create_timer(0.001, lambda: None, cycle=True)
        nodes = [other, driver]
        assert loop_cycle(nodes) is None  # rclpy's timers still: nothing to keep clear
        assert take_over_timers(nodes, 'main_loop') and loop_cycle(nodes) is tick.pacer
        assert loop_cycle([other]) is None and other.idle_work is None
        for node in nodes:
            node.destroy_node()


def test_use_sim_time_cannot_be_switched_on_under_a_timer_the_main_loop_paces():
    """The main loop paces on the monotonic clock: switched to /clock at run time, the stamps
    would follow it and the ticks would not. Refused, with the way that works; a node whose
    timers are still rclpy's follows the switch."""
    from elbow_common.node_main import ElbowNode, take_over_timers
    from elbow_common.testing import InProcess
    from rclpy.parameter import Parameter

    with InProcess() as ros:
        paced = ElbowNode('paced', [], standalone=False, context=ros.context)
        paced.create_timer(0.01, lambda: None)
        take_over_timers([paced], 'main_loop')
        (result,) = paced.set_parameters([Parameter('use_sim_time', value=True)])
        assert not result.successful and 'use_sim_time:=true' in result.reason, result
        assert 'timer_pacing:=ros_timer' in result.reason
        assert paced.get_clock().ros_time_is_active is False  # rclpy's TimeSource never saw it
        assert paced.get_parameter('use_sim_time').value is False
        assert paced.params.refused == 1
        assert paced.params.last_refused.startswith('use_sim_time: False -> True refused: ')
        # setting it to what it already is changes nothing, so it is not refused
        (result,) = paced.set_parameters([Parameter('use_sim_time', value=False)])
        assert result.successful and paced.params.refused == 1

        rclpy_timed = ElbowNode('rclpy_timed', [], standalone=False, context=ros.context)
        rclpy_timed.create_timer(0.01, lambda: None)
        assert take_over_timers([rclpy_timed], 'ros_timer') == []
        (result,) = rclpy_timed.set_parameters([Parameter('use_sim_time', value=True)])
        assert result.successful and rclpy_timed.get_clock().ros_time_is_active is True
        for node in (paced, rclpy_timed):
            node.destroy_node()
