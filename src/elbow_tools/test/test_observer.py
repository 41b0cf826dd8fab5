"""The observer's log of /diagnostics (elbow_tools.observer.DiagnosticsLog): per node, in
arrival order, with the stamp each node gave its report, and waits that end on a report;
and the bound on the observer's close (Observer.CLOSE_BOUND_S)."""

import subprocess
import sys
import textwrap
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from elbow_tools.observer import DiagnosticsLog, status_values


def report(stamp_s: float, *statuses) -> DiagnosticArray:
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_s), int(round(stamp_s % 1 * 1e9))
    return msg


def status(name: str, cycles: int) -> DiagnosticStatus:
    return DiagnosticStatus(name=name, level=b'\x00', values=[KeyValue(key='cycles', value=str(cycles))])


def test_reports_are_kept_per_node_with_their_stamps():
    log = DiagnosticsLog()
    log.add(report(100.25, status('plant_sim_node', 10), status('fk_node', 1)))
    log.add(report(100.75, status('plant_sim_node', 510)))
    stamped = log.stamped('plant_sim_node')
    assert [round(stamp, 6) for _, stamp, _ in stamped] == [100.25, 100.75]
    assert [status_values(s)['cycles'] for _, _, s in stamped] == ['10', '510']
    assert [t for t, _, _ in stamped] == [t for t, _ in log.of('plant_sim_node')]
    assert status_values(log.latest('plant_sim_node')[1]) == {'cycles': '510'}
    assert [status_values(s) for _, s in log.of('fk_node')] == [{'cycles': '1'}]
    assert log.latest('nobody') is None and log.stamped('nobody') == []
    log.clear()
    assert log.of('plant_sim_node') == [] and log.stamped('plant_sim_node') == []


def test_a_wait_ends_on_the_report_it_waits_for():
    log = DiagnosticsLog()
    log.add(report(1.0, status('plant_sim_node', 1)))
    assert log.wait('plant_sim_node', lambda s: status_values(s)['cycles'] == '7', timeout=0.2) is None
    adder = threading.Thread(target=lambda: log.add(report(2.0, status('plant_sim_node', 7))))
    adder.start()
    found = log.wait('plant_sim_node', lambda s: status_values(s)['cycles'] == '7', timeout=60)
    adder.join()
    assert found is not None and status_values(found[1]) == {'cycles': '7'}


STUCK_CLOSE = textwrap.dedent("""
    import ctypes
    from elbow_tools.observer import Observer
    Observer.CLOSE_BOUND_S = 1.0
    obs = Observer('elbow_close_probe', diagnostics=False, rosout=False)

    def stuck_shutdown(timeout_sec=None):
        ctypes.PyDLL(None).sleep(600)  # a C call that keeps the GIL, as a deadlocked rcl teardown does

    obs.executor.shutdown = stuck_shutdown
    print('closing', flush=True)
    obs.close()
    print('closed', flush=True)
""")


def test_a_close_that_sticks_prints_the_stacks_and_exits_1():
    """A teardown that never returns and keeps the GIL (a Fast DDS participant deadlocked,
    eProsima/Fast-DDS#6502): the bound ends the process with status 1 and every thread's
    stack, the stuck call in it, where the tool would otherwise never exit, even on Ctrl-C."""
    proc = subprocess.run([sys.executable, '-c', STUCK_CLOSE], capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)  # the bound, long before the sleep ends
    assert proc.returncode == 1, proc.stderr
    assert 'closing' in proc.stdout and 'closed' not in proc.stdout, proc.stdout
    assert 'Timeout' in proc.stderr, proc.stderr
    assert 'in stuck_shutdown' in proc.stderr and 'in close' in proc.stderr, proc.stderr
