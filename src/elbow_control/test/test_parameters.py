"""Every parameter of controller_node and reference_node, through the nodes' own parameter
services (as ``ros2 param`` uses them), in-process:

* every declared parameter (rclpy's built-ins are named and skipped) has a description and
  a range, or a set of choices, or is read-only, or is a string;
* a run-time set outside the range, not one of the choices, NaN, of the wrong type, or of
  a read-only parameter is refused with a reason, and the old value stays;
* the shipped values are the declared defaults (one default per parameter).
"""

from __future__ import annotations

import math

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters

from elbow_common.clock import FakeClock
from elbow_common.node_main import process_params
from elbow_common.params import defaults
from elbow_common.testing import InProcess
from elbow_control import controller_node, reference_node

RCLPY_BUILTINS = {'use_sim_time', 'start_type_description_service'}  # declared by rclpy itself
NODES = {'controller_node': (controller_node.ControllerNode, controller_node.node_params),
         'reference_node': (reference_node.ReferenceNode, reference_node.node_params)}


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
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)


class Services:
    def __init__(self, ros, target):
        self.ros, self.target = ros, target
        self.probe = ros.probe()
        self.clients = {}

    def call(self, srv_type, name, request):
        client = self.clients.get(name)
        if client is None:
            client = self.clients[name] = self.probe.create_client(srv_type, f'/{self.target}/{name}')
            self.ros.spin_until(client.service_is_ready, what=name)
        future = client.call_async(request)
        self.ros.spin_until(future.done, what=f'{name} answered')
        return future.result()

    def describe_all(self):
        names = self.call(ListParameters, 'list_parameters', ListParameters.Request()).result.names
        return self.call(DescribeParameters, 'describe_parameters',
                         DescribeParameters.Request(names=list(names))).descriptors

    def get(self, name):
        return value_of(self.call(GetParameters, 'get_parameters',
                                  GetParameters.Request(names=[name])).values[0])

    def set(self, name, value):
        return self.call(SetParameters, 'set_parameters', SetParameters.Request(
            parameters=[Parameter(name=name, value=pvalue(value))])).results[0]


def invalid_values(d):
    """(label, value) pairs a node must refuse for the parameter described by ``d``."""
    if d.read_only:
        return []
    if d.floating_point_range:
        r = d.floating_point_range[0]
        return [('above range', r.to_value + abs(r.to_value) + 1.0),
                ('below range', r.from_value - abs(r.from_value) - 1.0), ('NaN', math.nan),
                ('wrong type', 'fast')]
    if d.integer_range:
        r = d.integer_range[0]
        return [('above range', r.to_value + 1), ('below range', r.from_value - 1), ('wrong type', 1.5)]
    if d.additional_constraints.startswith('one of'):
        return [('not a choice', 'no_such_choice'), ('wrong type', 3)]
    return [('wrong type', 2.5)]


@pytest.fixture(scope='module', params=sorted(NODES))
def running(request):
    name = request.param
    with InProcess() as ros:
        node = ros.add(NODES[name][0](context=ros.context, clock=FakeClock()))
        yield name, node, Services(ros, name)


def test_every_parameter_is_described_and_bounded(running):
    name, node, services = running
    descriptors = services.describe_all()
    own = [d for d in descriptors if d.name not in RCLPY_BUILTINS]
    assert {d.name for d in own} == {p.name for p in NODES[name][1]() + process_params()}
    unbounded = [d.name for d in own if not (d.description.strip() and (
        d.floating_point_range or d.integer_range or d.additional_constraints.startswith('one of')
        or d.read_only or d.type == ParameterType.PARAMETER_STRING))]
    assert not unbounded, f'{name}: no description or no range/choices/read_only: {unbounded}'


def test_the_shipped_values_are_the_declared_defaults(running):
    name, node, services = running
    for param, value in defaults(NODES[name][1]()).items():
        got = services.get(param)
        assert got == value and type(got) is type(value), param


def test_invalid_run_time_sets_are_refused_and_the_old_value_stays(running):
    name, node, services = running
    tried = 0
    for d in services.describe_all():
        if d.name in RCLPY_BUILTINS:
            continue
        current = services.get(d.name)
        attempts = [('read-only', current)] if d.read_only else invalid_values(d)
        for label, value in attempts:
            result = services.set(d.name, value)
            assert not result.successful, f'{name}.{d.name} accepted {label} value {value!r}'
            assert result.reason.strip(), f'{name}.{d.name}: refused without a reason'
            after = services.get(d.name)
            assert after == current, (d.name, current, after)
            tried += 1
    assert tried >= 20
    assert node.params.changes == 0
