"""Real-time scheduling of the nodes (node_tools: realtime_priority, cpu_affinity,
cpu_dma_latency_us; elbow_control's realtime.yaml) and the diagnostics' latency window.

What must hold: a node asked for SCHED_FIFO / a CPU set / a wake-up latency either runs
with exactly that on every one of its threads (and drops the wake-up request when it
exits) or, where the OS refuses, does not start and says why in one line; a CPU list
that is malformed or names a CPU we do not have is refused; realtime.yaml only sets
parameters the nodes declare; LatencyWindow's figures are numpy's median and p99.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from elbow_control import graph as graph_mod
from elbow_control.launcher import find_executable
from elbow_fk import node_tools
from elbow_fk.parameter_files import read_yaml_mapping

from test_bad_files import assert_one_clear_line, run_node


def _fifo_allowed() -> bool:
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def _wakeup_request_allowed() -> bool:
    return os.access(node_tools.CPU_DMA_LATENCY, os.W_OK)


def _current_wakeup_latency_us() -> int:
    with open(node_tools.CPU_DMA_LATENCY, 'rb') as f:
        return int.from_bytes(f.read(4), sys.byteorder, signed=True)


def _wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'{what}: not within {timeout} s'
        time.sleep(0.05)


def _threads(pid: int) -> list[int]:
    return [int(t) for t in os.listdir(f'/proc/{pid}/task')]


def _start_reference_node(*params: str) -> subprocess.Popen:
    argv = [find_executable('elbow_control', 'reference_node'), '--ros-args', '-r',
            '__node:=elbow_rt_probe', '-r', '__ns:=/elbow_rt_test', *params]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL)


def _stop(proc: subprocess.Popen) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()


def _all_threads(pid: int, check) -> bool:
    try:
        return all(check(tid) for tid in _threads(pid))
    except (ProcessLookupError, FileNotFoundError):
        return False


# ------------------------------------------------------------------------------ parsing
@pytest.mark.parametrize('text, cpus', [('', set()), ('0', {0}), ('1,3', {1, 3}),
                                        ('0-2', {0, 1, 2}), (' 0 , 2-3 ', {0, 2, 3})])
def test_cpu_lists_in_taskset_syntax(text, cpus):
    assert node_tools.parse_cpu_list(text) == cpus


@pytest.mark.parametrize('text', ['a', '1-', '-1', '3-1', '0;1', '1.5'])
def test_malformed_cpu_lists_are_refused(text):
    with pytest.raises(node_tools.ConfigError, match='cpu_affinity'):
        node_tools.parse_cpu_list(text)


def test_node_refuses_a_cpu_it_does_not_have():
    missing = max(os.sched_getaffinity(0)) + 1
    proc = run_node('reference_node', '-p', f"cpu_affinity:='{missing}'")
    assert_one_clear_line(proc, 'reference_node', 'cpu_affinity', 'not available')


def test_node_refuses_a_malformed_cpu_list():
    proc = run_node('reference_node', '-p', "cpu_affinity:='one'")
    assert_one_clear_line(proc, 'reference_node', 'cpu_affinity', 'not a CPU number')


def test_priority_outside_its_range_is_refused():
    proc = run_node('reference_node', '-p', 'realtime_priority:=99')
    assert_one_clear_line(proc, 'reference_node', 'realtime_priority', '99')


# ------------------------------------------------------------------------------ running nodes
def test_every_thread_gets_the_priority_and_cpus_or_the_node_refuses():
    cpu = min(os.sched_getaffinity(0))
    proc = _start_reference_node('-p', 'realtime_priority:=7', '-p', f"cpu_affinity:='{cpu}'")
    try:
        if not _fifo_allowed():
            out, err = proc.communicate(timeout=30)
            assert proc.returncode == 2, err
            assert 'realtime_priority 7: SCHED_FIFO refused' in err, err
            return

        def scheduled(tid):
            return (os.sched_getscheduler(tid) == os.SCHED_FIFO
                    and os.sched_getparam(tid).sched_priority == 7
                    and os.sched_getaffinity(tid) == {cpu})
        _wait(lambda: proc.poll() is not None or _all_threads(proc.pid, scheduled), 30.0,
              'every thread SCHED_FIFO 7 on one CPU')
        assert proc.poll() is None, proc.stderr.read()
        assert len(_threads(proc.pid)) > 1  # rclpy's and Fast DDS's threads, not only main
    finally:
        assert _stop(proc) == 0


def test_normal_scheduling_is_left_alone_by_default():
    proc = _start_reference_node()
    try:
        _wait(lambda: proc.poll() is not None or len(_threads(proc.pid)) > 1, 30.0, 'node threads')
        line = proc.stderr.readline()  # the node is up once it logs
        assert 'publishing' in line, line
        assert all(os.sched_getscheduler(t) == os.SCHED_OTHER for t in _threads(proc.pid))
    finally:
        assert _stop(proc) == 0


@pytest.mark.skipif(not os.path.exists(node_tools.CPU_DMA_LATENCY), reason='no PM QoS device here')
def test_wakeup_latency_is_held_while_the_node_runs():
    if not _wakeup_request_allowed():
        proc = run_node('reference_node', '-p', 'cpu_dma_latency_us:=3')
        assert_one_clear_line(proc, 'reference_node', 'cpu_dma_latency_us 3')
        return
    before = _current_wakeup_latency_us()
    assert before > 3, f'another process already holds {before} us; cannot tell ours apart'
    proc = _start_reference_node('-p', 'cpu_dma_latency_us:=3')
    try:
        _wait(lambda: proc.poll() is not None or _current_wakeup_latency_us() == 3, 30.0,
              'the 3 us request in force')
        assert proc.poll() is None, proc.stderr.read()
    finally:
        assert _stop(proc) == 0
    assert _current_wakeup_latency_us() == before  # released with the node


# ------------------------------------------------------------------------------ the shipped profile
def test_realtime_yaml_sets_only_declared_parameters_of_graph_nodes():
    path = graph_mod.config_file('elbow_control', graph_mod.REALTIME_FILE)
    data = read_yaml_mapping(path, 'realtime parameters')
    declared = {p.name for p in node_tools.common_params()}
    assert set(data) == set(graph_mod.NODE_NAMES)
    for node, section in data.items():
        params = section['ros__parameters']
        assert set(params) <= declared, (node, set(params) - declared)
        if 'cpu_affinity' in params:
            assert node_tools.parse_cpu_list(params['cpu_affinity'])
    assert data['plant_sim_node']['ros__parameters']['realtime_priority'] > max(
        data[n]['ros__parameters'].get('realtime_priority', 0) for n in data if n != 'plant_sim_node')


def test_realtime_graph_layers_the_file_after_each_nodes_own():
    rt_file = graph_mod.config_file('elbow_control', graph_mod.REALTIME_FILE)
    plain = {s.name: s for s in graph_mod.elbow_graph()}
    for spec in graph_mod.elbow_graph(realtime=True):
        assert spec.params_files == plain[spec.name].params_files + (rt_file,)


# ------------------------------------------------------------------------------ latency window
@pytest.mark.parametrize('n', [1, 2, 3, 10, 4999, 5000, 5001, 12345])
def test_latency_window_figures_are_numpys(n):
    window = node_tools.LatencyWindow()
    values = np.random.default_rng(n).exponential(size=n)
    for v in values:
        window.add(float(v))
    kept = values[-5000:]
    summary = window.summary()
    assert summary['median_ms'] == pytest.approx(np.median(kept) * 1e3, rel=1e-12)
    assert summary['p99_ms'] == pytest.approx(np.percentile(kept, 99) * 1e3, rel=1e-12)
    assert summary['max_ms'] == pytest.approx(kept.max() * 1e3, rel=1e-12)
    assert summary['samples'] == n
