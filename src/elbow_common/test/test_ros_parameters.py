"""Declared parameters on a live node: start-up overrides checked with their origin, and
every run-time change checked, logged and counted."""

import pytest
from rclpy.parameter import Parameter

from elbow_common.params import ConfigError
from elbow_common.testing import InProcess

from probe_node import ProbeNode


def start(*args):
    ros = InProcess(['--ros-args', *args]).__enter__()
    try:
        return ros, ros.add(ProbeNode(context=ros.context))
    except Exception:
        ros.__exit__(None, None, None)
        raise


def test_start_up_overrides_an_integer_for_a_float():
    ros, node = start('-p', 'gain:=3', '-p', 'count:=4')
    try:
        assert node.params['gain'] == 3.0 and type(node.get_parameter('gain').value) is float
        assert node.params['count'] == 4
    finally:
        ros.__exit__(None, None, None)


@pytest.mark.parametrize('args, words', [
    (['-p', 'gian:=2.0'], ['-p gian:=2.0', 'fk_node has no parameter gian', 'did you mean gain?']),
    (['-p', 'gain:=20.0'], ['-p gain:=20.0', 'outside its range']),
    (['-p', 'mode:=c'], ['-p mode:=c', 'not one of a, b']),
    (['-p', 'gain:=fast'], ['-p gain:=fast', 'expected a number'])])
def test_bad_start_up_overrides_are_refused_naming_the_argument(args, words):
    with pytest.raises(ConfigError) as err:
        start(*args)
    for word in words:
        assert word in str(err.value)


def test_an_unknown_name_in_a_file_names_the_file(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('/**/fk_node:\n  ros__parameters:\n    cuont: 2\n')
    with pytest.raises(ConfigError, match=rf'{path}: fk_node has no parameter cuont \(did you mean count\?\)'):
        start('--params-file', str(path))


def test_run_time_changes_are_checked_logged_and_counted():
    ros, node = start()
    try:
        result = node.set_parameters([Parameter('gain', Parameter.Type.INTEGER, 4)])[0]
        assert result.successful, result.reason
        assert node.params['gain'] == 4.0 and type(node.get_parameter('gain').value) is float
        assert node.params.changes == 1 and node.params.last_change == 'gain: 1.5 -> 4.0'
        tight = node.set_parameters([Parameter('limit_s', value=0.02)])[0]
        assert tight.successful and node.params['limit_s'] == 0.02
        loose = node.set_parameters([Parameter('limit_s', value=0.05)])[0]
        assert not loose.successful and 'can only be lowered' in loose.reason
        assert node.params['limit_s'] == 0.02
        assert not node.set_parameters([Parameter('rate_hz', value=5.0)])[0].successful
        refused = node.set_parameters([Parameter('mode', value='z')])[0]
        assert not refused.successful and 'not one of' in refused.reason
        assert node.params.changes == 2
    finally:
        ros.__exit__(None, None, None)


def test_listeners_hear_accepted_changes_only():
    ros, node = start()
    heard = []
    node.params.on_change(lambda name, old, new: heard.append((name, old, new)))
    try:
        node.set_parameters([Parameter('count', value=5)])
        node.set_parameters([Parameter('count', value=50)])  # outside its range: refused
        assert heard == [('count', 3, 5)]
    finally:
        ros.__exit__(None, None, None)


def test_a_change_names_its_caller_and_a_refused_one_is_logged_counted_and_reported():
    from rcl_interfaces.srv import SetParameters

    from elbow_common.diagnostics import Diagnostics
    from elbow_common.ros_parameters import parameter_caller

    ros, node = start()
    try:
        diagnostics = Diagnostics(node, 1.0)
        tuner = ros.probe('tuner')
        client = tuner.create_client(SetParameters, '/fk_node/set_parameters')
        ros.spin_until(lambda: client.service_is_ready() and parameter_caller(node), 'the tuner on the graph')
        for value in (0.02, 0.05):  # tighten, then try to loosen the safety limit again
            request = SetParameters.Request(parameters=[Parameter('limit_s', value=value).to_parameter_msg()])
            future = client.call_async(request)
            ros.spin_until(future.done, f'the reply to limit_s {value}')
        assert node.params.last_change == 'limit_s: 0.05 -> 0.02 (by /tuner)'
        assert node.params.refused == 1
        assert node.params.last_refused.startswith('limit_s: 0.02 -> 0.05 refused: ')
        assert 'can only be lowered' in node.params.last_refused
        assert node.params.last_refused.endswith('(by /tuner)')
        shown = {k: v() for k, v in diagnostics.values.items() if k.startswith(('parameter', 'last_parameter'))}
        assert shown == {'parameter_changes': 1, 'last_parameter_change': node.params.last_change,
                         'parameter_refusals': 1, 'last_parameter_refusal': node.params.last_refused}
    finally:
        ros.__exit__(None, None, None)
