"""Plumbing shared by every elbow node: parameters with ranges, QoS, diagnostics,
input checks on stamped messages, and the common ``main``.

It lives in elbow_fk because every other elbow package already depends on it
(for the kinematics); it is the only ROS-facing module the nodes share.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_DOUBLE_ARRAY,
}


class ConfigError(Exception):
    """A start-up problem with a file or parameter: the node exits with one clear line."""


@dataclass(frozen=True)
class Param:
    """A declared parameter: default, description, and its admissible values."""

    name: str
    default: float | int | bool | str | list
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False  # only settable at start-up (files, rates, QoS)


def declare_parameters(node: Node, params: Iterable[Param]) -> dict:
    """Declare ``params`` on ``node`` (with ranges rclpy enforces on every set) and
    return their current values. Choices of string parameters are enforced too."""
    params = list(params)
    for p in params:
        kind = type(p.default)
        desc = ParameterDescriptor(name=p.name, type=_TYPES[kind], description=p.description,
                                   read_only=p.read_only)
        if p.range is not None:
            lo, hi = p.range
            if kind is float:
                desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                                step=0.0)]
            else:
                desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
            desc.additional_constraints = f'range [{lo}, {hi}]'
        if p.choices:
            desc.additional_constraints = 'one of: ' + ', '.join(p.choices)
        node.declare_parameter(p.name, p.default, desc)
    choices = {p.name: p.choices for p in params if p.choices}
    values = {p.name: node.get_parameter(p.name).value for p in params}
    for name, allowed in choices.items():
        if values[name] not in allowed:
            raise ConfigError(f'parameter {name}={values[name]!r} is not one of {", ".join(allowed)}')
    for p in params:
        if p.range is not None and type(p.default) is float and not math.isfinite(values[p.name]):
            raise ConfigError(f'parameter {p.name} must be finite')

    def check_choices(changes):
        for change in changes:
            allowed = choices.get(change.name)
            if allowed and change.value not in allowed:
                return SetParametersResult(
                    successful=False, reason=f'{change.name} must be one of {", ".join(allowed)}')
            if change.type_ == change.Type.DOUBLE and not math.isfinite(change.value):
                return SetParametersResult(successful=False, reason=f'{change.name} must be finite')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check_choices)
    return values


def common_params() -> list[Param]:
    """Parameters every elbow node has."""
    return [
        Param('executor', 'events', 'rclpy executor: events (rclpy.experimental.EventsExecutor, '
              'lower callback overhead) or single_threaded', choices=('events', 'single_threaded'),
              read_only=True),
        Param('qos_reliability', 'best_effort', 'reliability of the high-rate sensor and command '
              'topics (depth 1, keep last): best_effort drops a late sample instead of '
              'queueing it', choices=('best_effort', 'reliable'), read_only=True),
        Param('diagnostics_period_s', 0.5, 'period of the /diagnostics status [s]', (0.05, 10.0),
              read_only=True),
        Param('max_stamp_age_s', 0.2, 'samples whose header stamp is older than this are rejected [s]',
              (0.001, 10.0)),
        Param('max_stamp_lead_s', 0.01, 'samples stamped further in the future than this are '
              'rejected [s]', (0.0, 1.0)),
    ]


def stream_qos(reliability: str) -> QoSProfile:
    """QoS of the 1 kHz sensor and command topics: keep last 1 (only the newest sample matters)."""
    policy = ReliabilityPolicy.RELIABLE if reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=policy)


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class StampGuard:
    """Rejects samples stamped in the future, too old, or not newer than the last one."""

    def __init__(self, max_age_s: float, max_lead_s: float):
        self.max_age_s = max_age_s
        self.max_lead_s = max_lead_s
        self._last = -math.inf

    def reset(self):
        self._last = -math.inf

    def check(self, stamp_s: float, now_s: float) -> str | None:
        """None if acceptable, else the reason key."""
        if not math.isfinite(stamp_s) or stamp_s <= 0.0:
            return 'unstamped'
        if stamp_s > now_s + self.max_lead_s:
            return 'stamp_from_future'
        if stamp_s < now_s - self.max_age_s:
            return 'stamp_too_old'
        if stamp_s <= self._last:
            return 'out_of_order'
        self._last = stamp_s
        return None


class LatencyWindow:
    """Recent durations [s] for median/p99 reporting, without allocation per sample."""

    def __init__(self, size: int = 5000):
        self._buf = np.zeros(size)
        self._n = 0

    def add(self, value_s: float):
        self._buf[self._n % len(self._buf)] = value_s
        self._n += 1

    def summary(self) -> dict:
        data = self._buf[:min(self._n, len(self._buf))]
        if not len(data):
            return {}
        return {'median_ms': float(np.median(data) * 1e3),
                'p99_ms': float(np.percentile(data, 99) * 1e3),
                'max_ms': float(data.max() * 1e3), 'samples': int(self._n)}


class Diagnostics:
    """One node's entry on /diagnostics: a level and message, counters of rejected
    input by reason, and extra key/values. Publishes periodically and at once on
    every change of level."""

    def __init__(self, node: Node, period_s: float):
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.name = f'{node.get_name()}'
        self.level, self.message = OK, 'starting'
        self.rejected: Counter = Counter()
        self.values: dict[str, Callable[[], object] | object] = {}
        node.create_timer(period_s, self.publish)

    def set(self, level: int, message: str):
        changed = (level, message) != (self.level, self.message)
        self.level, self.message = level, message
        if changed:
            # one call site per severity: rclpy refuses a call site whose severity changes
            logger = self._node.get_logger()
            if level == OK:
                logger.info(message)
            elif level == WARN:
                logger.warning(message)
            else:
                logger.error(message)
            self.publish()

    def reject(self, reason: str, detail: str):
        """Count a rejected input; log at most once per reason per second."""
        self.rejected[reason] += 1
        self._node.get_logger().warning(f'rejected input ({reason}): {detail}',
                                        throttle_duration_sec=1.0)

    def publish(self):
        status = DiagnosticStatus(level=self.level, name=self.name, message=self.message,
                                  hardware_id='elbow')
        values = {f'rejected_{k}': v for k, v in sorted(self.rejected.items())}
        values['rejected_total'] = sum(self.rejected.values())
        for key, value in self.values.items():
            value = value() if callable(value) else value
            if isinstance(value, dict):  # one key per figure, so tools need not parse
                values.update({f'{key}_{k}': v for k, v in value.items()})
            else:
                values[key] = value
        status.values = [KeyValue(key=k, value=_fmt(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


def other_publishers(node: Node, topic: str) -> int:
    """Publishers on ``topic`` that are not ``node`` itself."""
    me = (node.get_name(), node.get_namespace())
    return sum(1 for info in node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
               if (info.node_name, info.node_namespace) != me)


def run(node_factory: Callable[[], Node], argv=None) -> int:
    """Common ``main`` of every elbow node.

    Start-up problems (ConfigError, or a file error raised by the core) end the
    process with one line naming the file and the problem, and status 2.

    SIGINT and SIGTERM are handled here, not by rclpy: rclpy's handlers never
    stop rclpy.experimental.EventsExecutor.spin() in this rclpy (measured: the
    process ignores both), and that spin() keeps the GIL, so no Python handler
    could run during it either. Spinning in short spin_once() slices lets the
    handler run within 0.1 s; the node's ``close()`` then runs while the context
    is still up, so it can still command the valves shut before the node goes.
    """
    argv = sys.argv if argv is None else argv
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    node = None
    try:
        try:
            node = node_factory()
        except (ConfigError, OSError, ValueError) as exc:
            print(f'{getattr(node_factory, "node_name", "elbow")}: error: {exc}', file=sys.stderr)
            return 2
        executor = (SingleThreadedExecutor() if node.get_parameter('executor').value == 'single_threaded'
                    else _events_executor())
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        return 0
    finally:
        if node is not None:
            close = getattr(node, 'close', None)
            if close is not None and rclpy.ok():
                close()
            node.destroy_node()
        rclpy.try_shutdown()


def _events_executor():
    from rclpy.experimental import EventsExecutor
    return EventsExecutor()


def monotonic() -> float:
    return time.monotonic()
