"""Declaring ``Param`` lists on an rclpy node: ranges and choices rclpy enforces, the
overrides of the node's command line applied with the project's own checks, and every
run-time change checked, logged and counted.

Start-up. The node's overrides (its parameter files and ``-p`` arguments, resolved by
``elbow_common.parameter_files.node_overrides`` exactly as rcl resolves them) are checked
here, not by rclpy: a name the node does not declare ends start-up with one line naming
it, its origin and the close match (rclpy would ignore it: a typo such as ``kpp`` left the
default in force); an integer for a float parameter is taken (``kp: 300``); any other bad
value is refused with its origin.

Run time. An integer for a float parameter is converted before rclpy's type check
(``ros2 param set /controller_node kp 300``). A read-only parameter is refused by rclpy, a
safety limit (``Param.tighten_only``) may only be lowered, choices and finiteness are
enforced. Each accepted change is logged as ``name: old -> new`` with the node that asked
(where the graph tells) and shows in the node's diagnostics.
"""

from __future__ import annotations

from typing import Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from elbow_common import node_main
from elbow_common.params import ConfigError, Param, ParameterValueError, by_name, close_match
from elbow_common.parameter_files import node_overrides

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_DOUBLE_ARRAY,
}
# parameters rclpy declares on every node by itself, and its QoS-override namespace
_RCLPY_OWN = ('use_sim_time', 'start_type_description_service')
_RCLPY_PREFIXES = ('qos_overrides.',)


def _descriptor(p: Param) -> ParameterDescriptor:
    desc = ParameterDescriptor(name=p.name, type=_TYPES[p.kind], description=p.description,
                               read_only=p.read_only)
    constraints = []
    if p.range is not None:
        lo, hi = p.range
        if p.kind is float:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                            step=0.0)]
        else:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        constraints.append(f'range [{lo}, {hi}]')
    if p.choices:
        constraints.append('one of: ' + ', '.join(p.choices))
    if p.tighten_only:
        constraints.append('safety limit: can only be lowered at run time')
    desc.additional_constraints = '; '.join(constraints)
    return desc


class DeclaredParameters(dict):
    """The current values of a node's declared parameters (a dict, so the 1 kHz paths read
    them without ``get_parameter``), kept up to date after every accepted change.

    ``changes`` counts the run-time changes and ``last_change`` describes the latest;
    ``on_change(callback)`` registers ``callback(name, old, new)`` for accepted changes.
    """

    def __init__(self, node: Node, params: Iterable[Param]):
        self._node = node
        self.spec = by_name(params)
        values = _startup_values(node, self.spec)
        for p in self.spec.values():
            node.declare_parameter(p.name, values[p.name], _descriptor(p), ignore_override=True)
        super().__init__(values)
        self.changes = 0
        self.last_change = ''
        self.refused = 0  # run-time changes refused (out of range, read-only, loosening a limit)
        self.last_refused = ''
        self._listeners = []
        node.add_pre_set_parameters_callback(self._coerce)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._applied)

    def on_change(self, callback) -> None:
        self._listeners.append(callback)

    # pre-set: runs before rclpy's type check; may replace the parameters
    def _coerce(self, parameters: list[Parameter]) -> list[Parameter]:
        out = []
        for param in parameters:
            p = self.spec.get(param.name)
            if p is not None and p.kind in (float, list):
                value = p.coerce(param.value)
                if value != param.value or type(value) is not type(param.value) or (
                        p.kind is list and any(type(v) is int for v in param.value or ())):
                    kind = Parameter.Type.DOUBLE if p.kind is float else Parameter.Type.DOUBLE_ARRAY
                    param = Parameter(param.name, kind, value)
            out.append(param)
        return out

    def _check(self, parameters: list[Parameter]) -> SetParametersResult:
        for param in parameters:
            p = self.spec.get(param.name)
            if p is None:
                continue
            problem = p.change_problem(self[p.name], param.value)
            if problem:
                return self.refuse(param.name, self[p.name], param.value, problem)
        return SetParametersResult(successful=True)

    def refuse(self, name: str, old, new, problem: str) -> SetParametersResult:
        """Count, log and return the refusal of a run-time change of ``name`` (one of the
        node's or rclpy's own): a refused attempt is news too (someone tried to loosen a
        safety limit?)."""
        self.refused += 1
        caller = parameter_caller(self._node)
        self.last_refused = (f'{name}: {old!r} -> {new!r} refused: {problem}'
                             + (f' (by {caller})' if caller else ''))
        self._node.get_logger().warning(f'parameter change {self.last_refused}')
        return SetParametersResult(successful=False, reason=problem)

    def _applied(self, parameters: list[Parameter]) -> None:
        for param in parameters:
            if param.name not in self.spec:
                continue
            old, new = self[param.name], param.value
            self[param.name] = new
            if old == new:
                continue
            self.changes += 1
            caller = parameter_caller(self._node)
            self.last_change = f'{param.name}: {old!r} -> {new!r}' + (f' (by {caller})' if caller else '')
            self._node.get_logger().warning(f'parameter {self.last_change}')
            for listener in self._listeners:
                listener(param.name, old, new)


def _startup_values(node: Node, spec: dict[str, Param]) -> dict:
    """Defaults with the node's command-line overrides applied and checked."""
    argv = node_main.ros_args(node.context)
    overrides = node_overrides(argv, node.get_name(), node.get_namespace())
    values = {name: p.default for name, p in spec.items()}
    for name, override in overrides.items():
        p = spec.get(name)
        if p is None:
            if name in _RCLPY_OWN or name.startswith(_RCLPY_PREFIXES):
                continue
            raise ConfigError(f'{override.origin}: {node.get_name()} has no parameter '
                              f'{name}{close_match(name, spec)}')
        problem = p.problem(override.value)
        if problem:
            error = ParameterValueError(name, problem)
            raise ConfigError(f'{override.origin}: {error}') from None
        values[name] = p.coerce(override.value)
    return values


def parameter_caller(node: Node) -> str:
    """The node(s) holding a client of this node's set_parameters service, as the graph
    shows them ('' if none is seen): who is changing our parameters. Read only when a
    change happens."""
    service = node.get_fully_qualified_name().rstrip('/') + '/set_parameters'
    callers = []
    try:
        for name, namespace in node.get_node_names_and_namespaces():
            if (name, namespace) == (node.get_name(), node.get_namespace()):
                continue
            clients = node.get_client_names_and_types_by_node(name, namespace)
            if any(c == service or c.endswith('/set_parameters_atomically') and
                   c.startswith(service.rsplit('/', 1)[0]) for c, _ in clients):
                callers.append((namespace.rstrip('/') + '/' + name))
    except Exception:  # the graph query is advice for a log line, never a reason to fail
        return ''
    return ' or '.join(sorted(set(callers)))


def declare_parameters(node: Node, params: Iterable[Param]) -> DeclaredParameters:
    """Declare ``params`` on ``node`` (see the module docstring); their current values."""
    return DeclaredParameters(node, params)
