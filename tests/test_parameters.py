"""Parameters of every node, through the nodes' own parameter services (as ``ros2 param``).

* every declared parameter (the nodes' own; rclpy's built-ins are named and skipped)
  has a description and a range, or a set of choices, or is read-only, or is a string;
* a run-time set outside the range (or not one of the choices, or NaN, or of the
  wrong type, or of a read-only parameter) is refused with a reason and the old value
  stays;
* a gain change while the controller runs causes no bump: a ki change is exactly
  continuous (the integral term carries on from where it was, only its rate changes), a
  kp change moves the duty by exactly the new proportional term (dkp * error) and
  nothing else (integral and derivative terms continue undisturbed).
"""

from __future__ import annotations

import math
import threading
import time

import pytest
from elbow_msgs.msg import ControllerState, ElbowAngles, Topics
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters

from elbow_control.graph import NODE_NAMES, elbow_graph
from elbow_control.graph_probe import wait_for_topics

RCLPY_BUILTINS = {'use_sim_time', 'start_type_description_service'}  # declared by rclpy itself
DEG = math.pi / 180.0


def call(node, srv_type, name: str, request, timeout: float = 10.0):
    client = node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=timeout), f'{name} did not appear'
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done():
            assert time.monotonic() < deadline, f'{name} did not answer'
            time.sleep(0.005)
        return future.result()
    finally:
        node.destroy_client(client)


def value_of(pv: ParameterValue):
    return {ParameterType.PARAMETER_BOOL: pv.bool_value, ParameterType.PARAMETER_INTEGER: pv.integer_value,
            ParameterType.PARAMETER_DOUBLE: pv.double_value, ParameterType.PARAMETER_STRING: pv.string_value,
            ParameterType.PARAMETER_DOUBLE_ARRAY: list(pv.double_array_value)}.get(pv.type)


def pvalue(value) -> ParameterValue:
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    if isinstance(value, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=list(value))


def set_param(node, target: str, name: str, value):
    result = call(node, SetParameters, f'/{target}/set_parameters',
                  SetParameters.Request(parameters=[Parameter(name=name, value=pvalue(value))]))
    return result.results[0]


def get_param(node, target: str, name: str):
    result = call(node, GetParameters, f'/{target}/get_parameters', GetParameters.Request(names=[name]))
    return value_of(result.values[0])


def describe_all(node, target: str):
    names = call(node, ListParameters, f'/{target}/list_parameters', ListParameters.Request()).result.names
    return call(node, DescribeParameters, f'/{target}/describe_parameters',
                DescribeParameters.Request(names=list(names))).descriptors


def invalid_values(d, current):
    """(label, value) pairs a node must refuse for the parameter described by ``d``."""
    out = []
    if d.floating_point_range:
        r = d.floating_point_range[0]
        out += [('above range', r.to_value + abs(r.to_value) + 1.0),
                ('below range', r.from_value - abs(r.from_value) - 1.0), ('NaN', math.nan),
                ('wrong type', 'fast')]
    elif d.integer_range:
        r = d.integer_range[0]
        out += [('above range', r.to_value + 1), ('below range', r.from_value - 1),
                ('wrong type', 1.5)]
    elif d.additional_constraints.startswith('one of'):
        out += [('not a choice', 'no_such_choice')]
    return out


@pytest.fixture(scope='class')
def graph(ros_node):
    """The whole graph (simulator inside), up for the tests of TestEveryNode only."""
    from elbow_control.launcher import LaunchedGraph
    g = LaunchedGraph(echo=False)
    try:
        g.start(elbow_graph(use_sim=True, profile='constant'))
        wait_for_topics(ros_node, {Topics.DUTY_CYCLES: (1, 1), Topics.PISTON_LENGTHS: (1, 1),
                                   Topics.MEASURED_ANGLES: (1, 1), Topics.REFERENCE_ANGLES: (1, 1)},
                        timeout=30.0)
        yield g
    finally:
        g.stop()


class TestEveryNode:
    @pytest.mark.parametrize('target', NODE_NAMES)
    def test_every_parameter_is_described_and_bounded(self, graph, ros_node, target):
        descriptors = describe_all(ros_node, target)
        own = [d for d in descriptors if d.name not in RCLPY_BUILTINS]
        assert len(own) >= 5
        unbounded = []
        for d in own:
            bounded = bool(d.floating_point_range or d.integer_range
                           or d.additional_constraints.startswith('one of') or d.read_only
                           or d.type == ParameterType.PARAMETER_STRING)
            if not (d.description.strip() and bounded):
                unbounded.append(d.name)
        assert not unbounded, f'{target}: no description or no range/choices/read_only: {unbounded}'
        print(f'\n{target}: {len(own)} parameters, '
              f'{sum(bool(d.floating_point_range or d.integer_range) for d in own)} with a range, '
              f'{sum(d.additional_constraints.startswith("one of") for d in own)} with choices, '
              f'{sum(d.read_only for d in own)} read-only; skipped rclpy built-ins '
              f'{sorted(d.name for d in descriptors if d.name in RCLPY_BUILTINS)}')

    @pytest.mark.parametrize('target', NODE_NAMES)
    def test_invalid_run_time_sets_are_refused_and_the_old_value_stays(self, graph, ros_node, target):
        tried = 0
        for d in describe_all(ros_node, target):
            if d.name in RCLPY_BUILTINS:
                continue
            current = get_param(ros_node, target, d.name)
            attempts = ([('read-only', current)] if d.read_only else invalid_values(d, current))
            for label, value in attempts:
                result = set_param(ros_node, target, d.name, value)
                assert not result.successful, f'{target}.{d.name} accepted {label} value {value!r}'
                assert result.reason.strip(), f'{target}.{d.name}: refused without a reason'
                after = get_param(ros_node, target, d.name)
                assert after == current or (isinstance(current, float) and math.isnan(current)
                                            and math.isnan(after)), (d.name, current, after)
                tried += 1
        assert tried >= 5
        assert not graph.early_exits


# ------------------------------------------------------------------------------------
# bumpless gain changes
# ------------------------------------------------------------------------------------

def stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def test_gain_changes_while_running_cause_no_bump(launched, ros_node):
    """Controller alone on a constant 1 deg flexion error (no saturation, constant
    measurement so the derivative is 0): ki 50 -> 100 then kp 100 -> 150 mid-run."""
    spec = next(s for s in elbow_graph() if s.name == 'controller_node').with_parameters(
        # generous timeouts: a loaded host must not make it restart (a reset PID) mid-test
        {'measurement_timeout_s': 2.0, 'reference_timeout_s': 5.0, 'kp': 100.0, 'ki': 50.0})
    states: list[ControllerState] = []
    lock = threading.Lock()

    def on_state(msg):
        with lock:
            states.append(msg)

    made = [ros_node.create_subscription(ControllerState, Topics.CONTROLLER_STATE, on_state, 1000)]
    meas = ros_node.create_publisher(ElbowAngles, Topics.MEASURED_ANGLES, 10)
    ref = ros_node.create_publisher(ElbowAngles, Topics.REFERENCE_ANGLES, 10)

    def feed():
        now = ros_node.get_clock().now().to_msg()
        r = ElbowAngles(theta=0.0, phi=45 * DEG)
        r.header.stamp = now
        ref.publish(r)
        m = ElbowAngles(theta=0.0, phi=44 * DEG)
        m.header.stamp = now
        meas.publish(m)

    timer = ros_node.create_timer(0.005, feed)
    try:
        launched.start([spec])
        deadline = time.monotonic() + 20.0
        while not (states and states[-1].mode == ControllerState.MODE_RUNNING):
            assert time.monotonic() < deadline, 'controller never RUNNING'
            time.sleep(0.02)
        marks = []
        for name, value in (('ki', 100.0), ('kp', 150.0)):
            time.sleep(0.3)
            with lock:
                marks.append(len(states))
            result = set_param(ros_node, 'controller_node', name, value)
            assert result.successful, result.reason
        time.sleep(0.3)
        with lock:
            run = sorted(states[marks[0] - 20:], key=lambda s: stamp_s(s.header))
        assert all(s.mode == ControllerState.MODE_RUNNING for s in run), \
            'the controller left RUNNING during the test (a restart would reset the PID)'
        # per step and piston: integral rate r = di / (e dt), e = -error (the PID's input)
        rates, jumps = [], []
        for a, b in zip(run, run[1:]):
            dt = stamp_s(b.header) - stamp_s(a.header)
            for i in range(2):
                e = -b.error[i]
                assert not b.saturated[i] and abs(e) > 1e-4
                rates.append(round(float((b.i_term[i] - a.i_term[i]) / (e * dt)), 6))
                jumps.append((b.duty[i] - a.duty[i], b.p_term[i] - a.p_term[i],
                              b.i_term[i] - a.i_term[i], b.d_term[i] - a.d_term[i], e))
        # ki: every step integrates at the old rate (50) or the new one (100) -- no step
        # rescales the stored integral, so the integral term is exactly continuous
        assert set(rates) <= {50.0, 100.0}, sorted(set(rates))
        assert 50.0 in rates and 100.0 in rates
        # duty = p + i + d at every step; the derivative stays 0; every change of the duty
        # is the integral's one-step increment plus, once, the proportional term's dkp * e
        kp_jumps = [j for j in jumps if abs(j[1]) > 1e-12]
        assert len(kp_jumps) == 2, kp_jumps  # one step, two pistons
        for d_duty, d_p, d_i, d_d, e in jumps:
            assert d_d == 0.0
            assert d_duty == pytest.approx(d_p + d_i, abs=1e-12)
            assert abs(d_i) <= 100.0 * abs(e) * 0.05  # an integral step of <= 50 ms, no kick
        for _, d_p, _, _, e in kp_jumps:
            assert d_p == pytest.approx((150.0 - 100.0) * e, rel=1e-9)
        print(f'\nki 50 -> 100: integral steps at rates {sorted(set(rates))} only (exactly '
              f'continuous); kp 100 -> 150: duty moved by dkp*e = '
              f'{", ".join(f"{j[1]:+.6f}" for j in kp_jumps)} and the integral step only')
    finally:
        ros_node.destroy_timer(timer)
        ros_node.destroy_publisher(meas)
        ros_node.destroy_publisher(ref)
        for s in made:
            ros_node.destroy_subscription(s)
