"""/diagnostics as a subscriber reads it: the level on the wire, the message, counters."""

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from elbow_common.diagnostics import ERROR, OK, WARN, Diagnostics
from elbow_common.status import level_of
from elbow_common.testing import InProcess


@pytest.mark.parametrize('level', [OK, WARN, ERROR])
def test_the_level_arrives_as_set(level):
    with InProcess() as ros:
        node = ros.probe('diag_source')
        diagnostics = Diagnostics(node, 10.0)
        diagnostics.values['figure'] = lambda: 1.25
        got = []
        ros.probe('diag_reader').create_subscription(DiagnosticArray, '/diagnostics',
                                                      lambda m: got.extend(m.status), 10)
        ros.spin_until(lambda: node.count_subscribers('/diagnostics') >= 1, 'discovery')
        diagnostics.reject('bad_thing', 'detail')
        diagnostics.set(level, f'level {level}')
        if level == OK:  # set() reports on a change only; 'starting' was OK already
            diagnostics.publish()
        ros.spin_until(lambda: any(s.message == f'level {level}' for s in got), 'the report')
        status = next(s for s in got if s.message == f'level {level}')
        assert level_of(status.level) == level
        values = {kv.key: kv.value for kv in status.values}
        assert values['rejected_bad_thing'] == '1' and values['rejected_total'] == '1'
        assert values['figure'] == '1.25' and status.hardware_id == 'elbow' and status.name == 'diag_source'


def test_reports_due_together_in_one_process_go_out_in_different_cycles():
    """Loop nodes of one process report at the ends of their cycles, REPORT_SPACING_S
    apart: due at once, they would make one cycle too long for the next sensor tick."""
    t = [1e9]  # later than any report another test sent on the real clock (process-wide)
    with InProcess() as ros:
        node = ros.probe('diag_spacing')
        sent = []
        pair = [Diagnostics(node, 10.0, monotonic=lambda: t[0]) for _ in range(2)]
        for i, diagnostics in enumerate(pair):
            diagnostics.on_report.append(lambda i=i: sent.append((i, t[0])))
            diagnostics.end_of_cycle()   # a loop is running
            diagnostics.on_period()      # both fall due in the same cycle...
        assert sent == []                # ...and wait for the end of it
        for diagnostics in pair:
            diagnostics.end_of_cycle()
        assert sent == [(0, 1e9)]      # one report in this cycle
        t[0] += 0.001
        pair[1].end_of_cycle()
        assert sent == [(0, 1e9)]      # the next cycle is too soon
        t[0] += Diagnostics.REPORT_SPACING_S
        pair[1].end_of_cycle()
        assert sent == [(0, 1e9), (1, t[0])]
        t[0] += Diagnostics.LOOP_IDLE_S  # no cycle any more: the timer reports itself
        pair[0].on_period()
        assert sent[-1] == (0, t[0])


def test_in_a_loop_with_a_cycle_the_report_goes_to_its_idle_time_in_steps():
    """Where the main loop keeps a cycle, the node's ``idle_work`` takes the report: its
    slow checks and its message as separate jobs (each in a cycle's idle half), and one
    report waiting at a time however long the loop takes to run them."""
    with InProcess() as ros:
        node = ros.probe('diag_deferred')
        jobs = []
        node.idle_work = jobs.append
        diagnostics = Diagnostics(node, 10.0)
        checks = []
        diagnostics.on_report.append(lambda: checks.append('graph'))
        diagnostics.values['figure'] = lambda: len(checks)
        got = []
        ros.probe('diag_deferred_reader').create_subscription(
            DiagnosticArray, '/diagnostics', lambda m: got.extend(m.status), 10)
        ros.spin_until(lambda: node.count_subscribers('/diagnostics') >= 1, 'discovery')
        diagnostics.end_of_cycle()   # a loop is running: no report at its end either
        diagnostics.on_period()
        diagnostics.on_period()      # due again before the loop found the time
        diagnostics.end_of_cycle()
        assert len(jobs) == 2 and checks == []  # nothing ran in the callbacks
        jobs.pop(0)()
        assert checks == ['graph']
        jobs.pop(0)()
        ros.spin_until(lambda: got, 'the report')
        assert {kv.key: kv.value for kv in got[0].values}['figure'] == '1'
        diagnostics.on_period()      # the next one may queue now
        assert len(jobs) == 2


@pytest.mark.parametrize('values', [[], [('latency_median_ms', '0.25'), ('ünï', ''), ('k' * 3, 'v' * 5)],
                                    [(f'key_{i}', str(i) * (i % 7)) for i in range(40)]])
@pytest.mark.parametrize('name, message', [('fk_node', 'receiving valid piston lengths'),
                                           ('', ''), ('a/b', 'émission ok')])
def test_a_report_encoded_raw_is_the_message_rclpy_would_send(values, name, message):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from rclpy.serialization import deserialize_message, serialize_message

    from elbow_common.diagnostics import encode_report

    data = encode_report(1_800_000_000, 5, WARN, name, message, 'elbow', values)
    back = deserialize_message(data, DiagnosticArray)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == (1_800_000_000, 5, '')
    (status,) = back.status
    assert level_of(status.level) == WARN
    assert (status.name, status.message, status.hardware_id) == (name, message, 'elbow')
    assert [(kv.key, kv.value) for kv in status.values] == values
    want = DiagnosticArray(status=[DiagnosticStatus(
        level=bytes([WARN]), name=name, message=message, hardware_id='elbow',
        values=[KeyValue(key=k, value=v) for k, v in values])])
    want.header.stamp.sec, want.header.stamp.nanosec = 1_800_000_000, 5
    assert len(serialize_message(want)) == len(data)  # the same layout, padding included
