"""The observer's log of /diagnostics (elbow_tools.observer.DiagnosticsLog): per node, in
arrival order, with the stamp each node gave its report, and waits that end on a report."""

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
