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
