"""Plumbing shared by every elbow node: parameters with ranges, QoS, diagnostics,
input checks on stamped messages, and the common ``main``.

It lives in elbow_fk because every other elbow package already depends on it
(for the kinematics); it is the only ROS-facing module the nodes share.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
# DDS participant profile of every node: 2 s discovery lease, user data over UDP only (the file says why)
FASTDDS_PROFILE = Path(__file__).resolve().parent / 'data' / 'fastdds_profile.xml'

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_DOUBLE_ARRAY,
}


class ConfigError(Exception):
    """A start-up problem with a file or parameter: the node exits with one clear line."""


class ParameterValueError(ConfigError):
    """A start-up parameter value rclpy refused (wrong type, outside its range); ``run``
    names the parameters file or ``-p`` argument it came from."""

    def __init__(self, name: str, problem: str):
        super().__init__(f'parameter {name}: {problem}')
        self.parameter = name


_TYPE_WORDS = {float: 'a floating-point number (written with a dot, e.g. 1.0)', int: 'an integer',
               bool: 'true or false', str: 'a string', list: 'a list of floating-point numbers'}


def _refused_value(node: Node, p: 'Param', exc: Exception) -> str:
    """Why rclpy refused the start-up value of ``p``, in words."""
    override = getattr(node, '_parameter_overrides', {}).get(p.name)
    value = getattr(override, 'value', None)
    if isinstance(exc, InvalidParameterTypeException):
        return f'expected {_TYPE_WORDS[type(p.default)]}, got {value!r} ({type(value).__name__})'
    if p.range is not None:
        return f'{value!r} is outside its range [{p.range[0]}, {p.range[1]}]'
    return str(exc.args[0] if exc.args else exc)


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
        try:
            node.declare_parameter(p.name, p.default, desc)
        except ParameterException as exc:  # a file or -p value of the wrong type / out of range
            raise ParameterValueError(p.name, _refused_value(node, p, exc)) from None
    choices = {p.name: p.choices for p in params if p.choices}
    values = {p.name: node.get_parameter(p.name).value for p in params}
    for name, allowed in choices.items():
        if values[name] not in allowed:
            raise ParameterValueError(name, f'{values[name]!r} is not one of {", ".join(allowed)}')
    for p in params:
        if p.range is not None and type(p.default) is float and not math.isfinite(values[p.name]):
            raise ParameterValueError(p.name, f'{values[p.name]!r}: must be finite')

    if 'realtime_priority' in values:  # common_params: refuse before the node does anything
        check_scheduling(values)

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
        Param('realtime_priority', 0, 'SCHED_FIFO priority of every thread of the node (its '
              'callbacks and Fast DDS\'s): 1-98 on a machine that runs the loop on dedicated '
              'cores, 0 = the normal time-sharing scheduler. Needs CAP_SYS_NICE or an rtprio '
              'limit; the node refuses to start without it', (0, 98), read_only=True),
        Param('cpu_dma_latency_us', -1, 'while the node runs, ask Linux (PM QoS, '
              '/dev/cpu_dma_latency) to keep every CPU in idle states that wake within this '
              'many microseconds: 0 = poll, no sleep state (a 1 kHz callback then runs ~4x faster '
              'on a KVM guest: caches stay warm); -1 = no request. System-wide, costs idle '
              'power; needs write access to the device', (-1, 100000), read_only=True),
        Param('cpu_affinity', '', 'CPUs every thread of the node may run on, as taskset -c '
              'takes them (e.g. "1" or "0,2-3"); empty = all. A loop node alone on a core '
              'keeps its caches warm', read_only=True),
    ]


def parse_cpu_list(text: str) -> set[int]:
    """'0,2-3' -> {0, 2, 3}; '' -> set(). ConfigError on anything else."""
    cpus: set[int] = set()
    for part in filter(None, (p.strip() for p in text.split(','))):
        lo, sep, hi = part.partition('-')
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ConfigError(f'cpu_affinity {text!r}: {part!r} is not a CPU number or range') from None
        if first < 0 or last < first:
            raise ConfigError(f'cpu_affinity {text!r}: {part!r} is not a CPU number or range')
        cpus.update(range(first, last + 1))
    return cpus


def check_scheduling(values: dict) -> None:
    """Refuse (ConfigError) scheduling parameters the OS will not grant, at declaration,
    so the node never starts half-configured; ``run`` applies them to every thread."""
    cpus = parse_cpu_list(values['cpu_affinity'])
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise ConfigError(f'cpu_affinity {values["cpu_affinity"]!r}: CPU(s) {sorted(cpus - allowed)} '
                          f'not available (this process may use {sorted(allowed)})')
    if values['realtime_priority']:
        set_realtime_priority(values['realtime_priority'], threads=[threading.get_native_id()])
    if values['cpu_dma_latency_us'] >= 0 and not os.access(CPU_DMA_LATENCY, os.W_OK):
        raise ConfigError(f'cpu_dma_latency_us {values["cpu_dma_latency_us"]}: cannot hold a request '
                          f'on {CPU_DMA_LATENCY}: ' + ('not writable by this user'
                                                      if CPU_DMA_LATENCY.exists() else 'no such device'))


def set_cpu_affinity(text: str) -> None:
    """Restrict every thread of this process to the CPUs of ``text`` (taskset -c syntax;
    empty: leave it). Threads created later inherit it. ConfigError if a CPU is not ours."""
    cpus = parse_cpu_list(text)
    if not cpus:
        return
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise ConfigError(f'cpu_affinity {text!r}: CPU(s) {sorted(cpus - allowed)} not available '
                          f'(this process may use {sorted(allowed)})')
    for tid in sorted(int(t) for t in os.listdir('/proc/self/task')):
        try:
            os.sched_setaffinity(tid, cpus)
        except ProcessLookupError:
            pass


CPU_DMA_LATENCY = Path('/dev/cpu_dma_latency')


def request_cpu_wakeup_latency(microseconds: int):
    """Hold a PM QoS request for CPU wake-up latency <= ``microseconds`` (-1: none). The
    request lasts while the returned file stays open (the kernel's rule), so keep it for
    the node's lifetime. Raises ConfigError if the device is missing or not writable."""
    if microseconds < 0:
        return None
    try:
        handle = open(CPU_DMA_LATENCY, 'wb', buffering=0)
        handle.write(int(microseconds).to_bytes(4, sys.byteorder, signed=True))
    except OSError as exc:
        raise ConfigError(f'cpu_dma_latency_us {microseconds}: cannot hold a request on '
                          f'{CPU_DMA_LATENCY}: {exc.strerror or exc}') from None
    return handle


def set_realtime_priority(priority: int, threads: Iterable[int] | None = None) -> None:
    """Put every thread of this process (or ``threads``) under SCHED_FIFO at ``priority``
    (0: leave the scheduler alone). Threads created later inherit it from their creator
    (Linux), so call this once the node and its executor exist. ConfigError if refused."""
    if priority == 0:
        return
    param = os.sched_param(priority)
    if threads is None:
        threads = sorted(int(t) for t in os.listdir('/proc/self/task'))
    try:
        for tid in threads:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except ProcessLookupError:  # a thread that ended meanwhile
                pass
    except PermissionError:
        raise ConfigError(f'realtime_priority {priority}: SCHED_FIFO refused by the OS (needs '
                          'CAP_SYS_NICE or an rtprio limit, e.g. in /etc/security/limits.conf)') from None


def stream_qos(reliability: str) -> QoSProfile:
    """QoS of the 1 kHz sensor and command topics: keep last 1 (only the newest sample matters)."""
    policy = ReliabilityPolicy.RELIABLE if reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=policy)


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def clock_ns(node: Node) -> Callable[[], int]:
    """A cheap ``node.get_clock().now().nanoseconds`` for the 1 kHz paths: the same clock
    (ROS time, so use_sim_time is honoured) read straight from its rcl handle, without
    building a Time object each call (measured ~0.5 us instead of ~3 us)."""
    handle = node.get_clock().handle
    return lambda: handle.get_now().nanoseconds


def set_stamp(stamp, nanoseconds: int) -> None:
    """Write ``nanoseconds`` into a builtin_interfaces/Time in place (as Time.to_msg does)."""
    stamp.sec, stamp.nanosec = divmod(nanoseconds, 1_000_000_000)


class ParameterCache(dict):
    """Current values of a node's parameters, updated by a post-set callback, so the
    per-sample callbacks read a dict instead of calling get_parameter() each time.
    Validation is unchanged: only values rclpy (ranges) and the node's own set
    callbacks accepted ever reach the cache."""

    def __init__(self, node: Node, values: dict):
        super().__init__(values)
        node.add_post_set_parameters_callback(self._update)

    def _update(self, params):
        for p in params:
            if p.name in self:
                self[p.name] = p.value


class StampGuard:
    """Rejects samples stamped in the future, too old, or not newer than the last one."""

    def __init__(self, max_age_s: float, max_lead_s: float):
        self.max_age_s = max_age_s
        self.max_lead_s = max_lead_s
        self._last = -math.inf

    def reset(self):
        self._last = -math.inf

    def follow(self, node: Node, age_key: str = 'max_stamp_age_s',
               lead_key: str = 'max_stamp_lead_s') -> 'StampGuard':
        """Keep the limits equal to the node's parameters ``age_key`` / ``lead_key`` when
        they are set at run time (after rclpy and the node's callbacks accepted them)."""
        def update(params):
            for p in params:
                if p.name == age_key:
                    self.max_age_s = p.value
                elif p.name == lead_key:
                    self.max_lead_s = p.value
        node.add_post_set_parameters_callback(update)
        return self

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
        # np.median + np.percentile's linear rule from one partial sort: it runs in the
        # 1 kHz thread (at the diagnostics rate), three times cheaper than the two calls
        n = len(data)
        ranks = [(n - 1) * q for q in (0.5, 0.99)]
        kth = sorted({int(math.floor(r)) for r in ranks} | {int(math.ceil(r)) for r in ranks} | {n - 1})
        part = np.partition(data, kth)

        def quantile(r):
            lo, hi = int(math.floor(r)), int(math.ceil(r))
            return part[lo] + (part[hi] - part[lo]) * (r - lo)
        return {'median_ms': float(quantile(ranks[0]) * 1e3),
                'p99_ms': float(quantile(ranks[1]) * 1e3),
                'max_ms': float(part[n - 1] * 1e3), 'samples': int(self._n)}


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
        self._due = False
        self._cycle_seen = -math.inf  # monotonic time of the last end_of_cycle()
        node.create_timer(period_s, self._on_timer)

    # A report costs 0.3-0.5 ms in a 1 kHz node (its values, the message, publish):
    # sent from the timer it delays the next sample past its period (measured: most of
    # the loop's late cycles came at the nodes' 2 Hz report times). While a loop runs,
    # the report waits for the end of the node's cycle, the idle time before the next
    # sample; with no cycle for LOOP_IDLE_S the timer sends it itself.
    LOOP_IDLE_S = 0.05

    def _on_timer(self):
        if self._due or time.monotonic() - self._cycle_seen >= self.LOOP_IDLE_S:
            self._due = False
            self.publish()
        else:
            self._due = True

    def end_of_cycle(self):
        """Call at the end of a loop callback, after its output went out: a report that
        fell due during the cycle is sent now."""
        self._cycle_seen = time.monotonic()
        if self._due:
            self._due = False
            self.publish()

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


def _ros_arguments(argv) -> list[tuple[str, str]]:
    """(flag, value) pairs of the ``--params-file``, ``-p`` and ``-r`` ROS arguments."""
    args, out, inside = list(argv), [], False
    for i, a in enumerate(args):
        if a == '--ros-args':
            inside = True
        elif a == '--':
            inside = False
        elif inside and a in ('--params-file', '-p', '--param', '-r', '--remap') and i + 1 < len(args):
            out.append(('-p' if a == '--param' else '-r' if a == '--remap' else a, args[i + 1]))
    return out


def check_parameter_files(argv) -> str | None:
    """The problem with the first ``--params-file`` that cannot be read or is not YAML
    (one line naming it), else None."""
    import yaml
    for flag, path in _ros_arguments(argv):
        if flag != '--params-file':
            continue
        try:
            with open(path, encoding='utf-8') as f:
                data = yaml.safe_load(f)
        except OSError as exc:
            return f'{path}: cannot read parameters file ({exc.strerror})'
        except (yaml.YAMLError, UnicodeDecodeError) as exc:
            from elbow_fk.parameter_files import yaml_problem
            return f'{path}: not a valid YAML parameters file ({yaml_problem(exc)})'
        if not isinstance(data, dict):
            return f'{path}: not a parameters file (expected <node name>: ros__parameters: ...)'
    return None


def parameter_origin(argv, node_name: str, parameter: str) -> str:
    """Where the start-up value of ``parameter`` came from: its ``-p`` argument (those win),
    else the last ``--params-file`` that sets it for ``node_name`` or ``/**``."""
    import yaml
    pairs = _ros_arguments(argv)
    for flag, value in pairs:
        if flag == '-r' and value.startswith('__node:='):
            node_name = value.split(':=', 1)[1]
    origin = 'the command line'
    for flag, value in pairs:
        if flag == '-p' and value.split(':=', 1)[0] == parameter:
            return f'-p {value}'
        if flag == '--params-file':
            try:
                with open(value, encoding='utf-8') as f:
                    data = yaml.safe_load(f) or {}
            except (OSError, yaml.YAMLError, UnicodeDecodeError):
                continue
            for section in ('/**', node_name, '/' + node_name):
                entry = data.get(section) if isinstance(data, dict) else None
                params = entry.get('ros__parameters') if isinstance(entry, dict) else None
                if isinstance(params, dict) and parameter in params:
                    origin = value
    return origin


def use_dds_profile() -> None:
    """Give this process's DDS participants the elbow profile (``FASTDDS_PROFILE``) unless
    the environment names a profile file already (a user's own file wins).

    Call it before the process's first ``rclpy.init``: Fast DDS reads the file once. Every
    elbow process does, nodes and tools alike: a crashed process's endpoints then leave
    the graph within 2 s, not Fast DDS's default 20 s, and no process can block another's
    ``publish()`` for 1 s by stopping while it holds a shared-memory port's lock (a
    stopped ``elbow topic echo`` included).
    """
    os.environ.setdefault('FASTDDS_DEFAULT_PROFILES_FILE', str(FASTDDS_PROFILE))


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
    use_dds_profile()
    name = getattr(node_factory, 'node_name', 'elbow')
    # rcl's own parse errors come with a C log line and a traceback: check files first
    problem = check_parameter_files(argv)
    if problem is None:
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:  # rclpy's RCLError: arguments rcl could not parse
            problem = str(exc).split(', at /')[0].replace('\n', ' ')
    if problem is not None:
        print(f'{name}: error: {problem}', file=sys.stderr)
        return 2
    stop = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    node = None
    try:
        try:
            node = node_factory()
        except (ConfigError, OSError, ValueError) as exc:
            where = (parameter_origin(argv, name, exc.parameter) + ': '
                     if isinstance(exc, ParameterValueError) else '')
            print(f'{name}: error: {where}{exc}', file=sys.stderr)
            return 2
        executor = (SingleThreadedExecutor() if node.get_parameter('executor').value == 'single_threaded'
                    else _events_executor())
        executor.add_node(node)
        try:
            set_cpu_affinity(node.get_parameter('cpu_affinity').value)
            set_realtime_priority(node.get_parameter('realtime_priority').value)
            wakeup_request = request_cpu_wakeup_latency(node.get_parameter('cpu_dma_latency_us').value)
        except ConfigError as exc:
            print(f'{name}: error: {exc}', file=sys.stderr)
            return 2
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        if wakeup_request is not None:
            wakeup_request.close()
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
