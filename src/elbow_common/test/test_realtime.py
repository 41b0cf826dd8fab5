"""Real-time scheduling of a node's process: applied to every thread, or refused at start
with one line; malformed CPU lists refused; LatencyWindow's figures are numpy's."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from elbow_common import realtime
from elbow_common.latency import LatencyWindow
from elbow_common.params import ConfigError

from test_node_main import one_clear_line, run_probe

PROBE = Path(__file__).with_name('probe_node.py')


def _fifo_allowed() -> bool:
    probe = 'import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))'
    return subprocess.run([sys.executable, '-c', probe], capture_output=True).returncode == 0


def _threads(pid: int) -> list[int]:
    return [int(t) for t in os.listdir(f'/proc/{pid}/task')]


@pytest.mark.parametrize('text, cpus', [('', set()), ('0', {0}), ('1,3', {1, 3}),
                                        ('0-2', {0, 1, 2}), (' 0 , 2-3 ', {0, 2, 3})])
def test_cpu_lists_in_taskset_syntax(text, cpus):
    assert realtime.parse_cpu_list(text) == cpus


@pytest.mark.parametrize('text', ['a', '1-', '-1', '3-1', '0;1', '1.5'])
def test_malformed_cpu_lists_are_refused(text):
    with pytest.raises(ConfigError, match='cpu_affinity'):
        realtime.parse_cpu_list(text)


def test_a_cpu_we_do_not_have_is_refused():
    missing = max(os.sched_getaffinity(0)) + 1
    one_clear_line(run_probe('-p', f"cpu_affinity:='{missing}'"), 'cpu_affinity', 'not available')


def test_a_priority_outside_its_range_is_refused():
    one_clear_line(run_probe('-p', 'realtime_priority:=99'), 'realtime_priority', '99')


def test_every_thread_gets_the_priority_and_cpu_or_the_process_refuses():
    cpu = min(os.sched_getaffinity(0))
    proc = subprocess.Popen([sys.executable, str(PROBE), '--ros-args', '-p', 'realtime_priority:=7',
                             '-p', f"cpu_affinity:='{cpu}'"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    try:
        if not _fifo_allowed():
            _, err = proc.communicate(timeout=60)
            assert proc.returncode == 2 and 'SCHED_FIFO refused' in err, err
            return
        for line in proc.stderr:
            if 'probe up' in line:
                break
        time.sleep(0)  # the threads exist once the node logged; the scheduling was applied after
        deadline = time.monotonic() + 60

        def scheduled():
            return all(os.sched_getscheduler(t) == os.SCHED_FIFO and os.sched_getparam(t).sched_priority == 7
                       and os.sched_getaffinity(t) == {cpu} for t in _threads(proc.pid))
        while not scheduled():
            assert time.monotonic() < deadline and proc.poll() is None, 'never scheduled'
            time.sleep(0.05)
        assert len(_threads(proc.pid)) > 1  # rclpy's and Fast DDS's threads, not only main
    finally:
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0


@pytest.mark.parametrize('n', [1, 2, 3, 10, 4999, 5000, 5001, 12345])
def test_latency_window_figures_are_numpys(n):
    window = LatencyWindow()
    values = np.random.default_rng(n).exponential(size=n)
    for v in values:
        window.add(float(v))
    kept = values[-5000:]
    summary = window.summary()
    assert summary['median_ms'] == pytest.approx(np.median(kept) * 1e3, rel=1e-12)
    assert summary['p99_ms'] == pytest.approx(np.percentile(kept, 99) * 1e3, rel=1e-12)
    assert summary['max_ms'] == pytest.approx(kept.max() * 1e3, rel=1e-12)
    assert summary['samples'] == n
