"""The one ``main`` of every elbow process: one node (``run``) or several in one process
(``run_composed``, the container), with the signal handling, the executor and the
process's real-time scheduling in one place.

Start-up problems (a ConfigError, a file error raised by a core) end the process with one
line naming the node, the file or argument and the problem, and status 2.

SIGINT and SIGTERM are handled here, not by rclpy: rclpy's handlers never stop
rclpy.experimental.EventsExecutor.spin() (measured: the process ignores both), and that
spin() keeps the GIL, so no Python handler could run during it either. Spinning in short
spin_once() slices lets the handler run within 0.1 s; each node's ``close()`` then runs
while the context is still up, so it can still command the valves shut before it goes.
"""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import signal
import sys
import time
from typing import Callable, Sequence

from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from elbow_common import realtime
from elbow_common.dds import Presigned, use_dds_profile
from elbow_common.names import GRAPH_NODE_NAMES
from elbow_common.pacing import CyclePacer, TimerSchedule
from elbow_common.params import ConfigError, Param
from elbow_common.parameter_files import check_parameter_files, node_identity, unknown_sections

#: once a stop was asked for, the nodes' last words and rclpy's teardown must be over within
#: this [s]; a process stuck past it prints every thread's stack and exits 1 (faulthandler's
#: watchdog is a C thread: it fires even if the stuck call holds the GIL), instead of waiting
#: for launch's SIGKILL with nothing said
SHUTDOWN_WATCHDOG_S = 3.0
#: the longest the main loop spins before it looks at the stop flag again [s]
IDLE_SLICE_S = 0.1

_ARGS: dict[int, list[str]] = {}


class StopSignals:
    """While active, SIGINT/SIGTERM (and any of ``signals``) are only counted: the loop that
    holds it polls ``count`` and ends in its own time (after its nodes' last words).
    Used by every elbow main loop: the nodes', the tools', the launcher's. Outside the main
    thread (where Python cannot install handlers) it does nothing."""

    def __init__(self, signals=(signal.SIGINT, signal.SIGTERM), on_signal=None):
        self.signals = tuple(signals)
        self.count = 0
        self._on_signal = on_signal
        self._previous = {}

    def _handler(self, signum, _frame):
        self.count += 1  # only plain assignments here: the loop polls
        if self._on_signal is not None:
            self._on_signal(self.count)

    def __bool__(self) -> bool:
        return self.count > 0

    def __enter__(self) -> 'StopSignals':
        import threading
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handler) for s in self.signals}
        return self

    def __exit__(self, *exc):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


def process_params() -> list[Param]:
    """Parameters of a process, not of one node: declared by a node running alone, or by
    the container for all the nodes it holds."""
    return [
        Param('executor', 'events', 'rclpy executor: events (rclpy.experimental.EventsExecutor, '
              'lower callback overhead) or single_threaded', choices=('events', 'single_threaded'),
              read_only=True),
        Param('timer_pacing', 'main_loop', 'what runs the nodes\' timers (a driver\'s sensor '
              'cycle, reference_node\'s publishing, watchdogs, diagnostics): main_loop = the '
              'process\'s main loop waits in the executor until the next deadline and runs it '
              'on the executor thread (one wake-up per cycle); ros_timer = rclpy timers (under '
              'use_sim_time always: they follow /clock)',
              choices=('main_loop', 'ros_timer'), read_only=True),
    ] + realtime.realtime_params()


def init(args: Sequence[str] | None = None, context: Context | None = None) -> Context:
    """``rclpy.init`` with the nodes' DDS profile and without rclpy's signal handlers,
    remembering ``args``: each node reads its overrides from them (``ros_args``)."""
    use_dds_profile()
    context = context or rclpy.get_default_context()
    rclpy.init(args=list(args) if args is not None else None, context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    _ARGS[id(context)] = list(args or [])
    return context


def ros_args(context: Context) -> list[str]:
    """The arguments ``init`` was given for ``context`` ([] if it was not used)."""
    return _ARGS.get(id(context), [])


class NodeClock:
    """The ``elbow_common.clock`` interface over a node: stamps in the node's ROS time
    (use_sim_time honoured), timeouts on the OS monotonic clock. ``stamp_now_ns`` reads the
    rcl clock handle directly (~0.5 us instead of ~3 us for ``get_clock().now()``)."""

    def __init__(self, node: Node):
        self._get_now = node.get_clock().handle.get_now

    def stamp_now_ns(self) -> int:
        return self._get_now().nanoseconds

    def stamp_now(self) -> float:
        return self._get_now().nanoseconds * 1e-9

    monotonic = staticmethod(time.monotonic)


class ElbowNode(Node):
    """Base of every elbow node: its ``params`` declared with ``elbow_common.ros_parameters``
    (plus the process parameters when it runs alone), a ``NodeClock``, and ``close()`` for
    its last words at shutdown. ``node_options`` go to rclpy's Node (e.g. ``context``)."""

    def __init__(self, name: str, params: list[Param], *, standalone: bool = True, **node_options):
        from elbow_common.ros_parameters import declare_parameters
        self.node_timers: list[NodeTimer] = []  # what the main loop may take over
        #: where the node hands long work that may wait (its reports): the process's main
        #: loop sets it when the loop has a cycle (``TimerSchedule.defer``); None: no cycle
        #: to keep clear, the node runs the work itself
        self.idle_work: Callable[[Callable[[], None]], None] | None = None
        super().__init__(name, **node_options)
        self.params = declare_parameters(self, params + (process_params() if standalone else []))
        self.clock = NodeClock(self)
        # called before rclpy's TimeSource sees the change (rclpy calls the latest first)
        self.add_on_set_parameters_callback(self._check_clock_change)

    def _check_clock_change(self, parameters) -> SetParametersResult:
        """Refuse switching ``use_sim_time`` at run time while the main loop paces this
        node's timers on the monotonic clock: its stamps would follow /clock and its ticks
        would not (a simulated second would no longer be a tick's second)."""
        for param in parameters:
            if param.name != 'use_sim_time' or param.value == self.get_clock().ros_time_is_active:
                continue
            if any(timer.paced_by_main_loop for timer in self.node_timers):
                return self.params.refuse(
                    'use_sim_time', self.get_clock().ros_time_is_active, param.value,
                    'this node\'s timers are paced by the process\'s main loop on the monotonic '
                    'clock (timer_pacing main_loop), which cannot follow /clock: start the node '
                    'with use_sim_time:=true (its timers then stay rclpy\'s) or with '
                    'timer_pacing:=ros_timer')
        return SetParametersResult(successful=True)

    def create_timer(self, timer_period_sec, callback, *args, cycle: bool = False,
                     **kwargs) -> 'NodeTimer':
        """A periodic callback: an rclpy timer (any executor runs it) that the process's main
        loop takes over where ``timer_pacing`` says so (``NodeTimer``). ``cycle``: this is
        the loop's cycle (a driver's sensor tick), whose idle time the loop keeps for work
        deferred to it (``idle_work``)."""
        timer = NodeTimer(self, timer_period_sec, callback, *args, **kwargs)
        timer.is_cycle = cycle
        self.node_timers.append(timer)
        return timer

    def close(self) -> None:
        """Called once at shutdown while the context is still up (valves closed here)."""


class NodeTimer:
    """An ElbowNode's timer: an rclpy timer, with the callback's signature worked out once
    (``dds.Presigned``), until ``take_over`` hands it to the main loop (a ``CyclePacer`` on
    the monotonic clock, elbow_common.pacing says why). ``timer_period_ns`` follows both."""

    def __init__(self, node: Node, period_s: float, callback, *args, **kwargs):
        self.callback = callback
        self._node = node
        self._ros = Node.create_timer(node, period_s, Presigned(callback), *args, **kwargs)
        self._pacer: CyclePacer | None = None
        # a timer on a clock of its own (or with other options) stays rclpy's
        self.can_take_over = not args and not kwargs
        self.is_cycle = False  # the loop's cycle (ElbowNode.create_timer)

    @property
    def paced_by_main_loop(self) -> bool:
        """True once ``take_over`` gave the callback to the main loop's monotonic clock."""
        return self._pacer is not None

    @property
    def pacer(self) -> CyclePacer | None:
        """The main loop's pacer of this timer (None while it is rclpy's)."""
        return self._pacer

    @property
    def timer_period_ns(self) -> int:
        if self._pacer is not None:
            return round(self._pacer.period_s * 1e9)
        return self._ros.timer_period_ns

    @timer_period_ns.setter
    def timer_period_ns(self, value: int) -> None:
        if self._pacer is not None:
            self._pacer.set_period(value * 1e-9)
        else:
            self._ros.timer_period_ns = value

    def take_over(self, monotonic=time.monotonic) -> CyclePacer:
        """The rclpy timer destroyed, the same period and callback as a pacer."""
        self._pacer = CyclePacer(self._ros.timer_period_ns * 1e-9, self.callback, monotonic)
        self._node.destroy_timer(self._ros)
        self._ros = None
        return self._pacer


class _ContainerNode(ElbowNode):
    def __init__(self):
        super().__init__('elbow_container', [])


def _executor(kind: str, context: Context):
    if kind == 'single_threaded':
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def _process_values(argv, name: str) -> dict:
    """The process parameters the command line gives the process's node ``name``."""
    from elbow_common.parameter_files import node_identity, node_overrides
    from elbow_common.params import overlay
    names = {p.name for p in process_params()}
    node, namespace = node_identity(argv, name)
    given = {k: o.value for k, o in node_overrides(argv, node, namespace).items() if k in names}
    return overlay(process_params(), given, 'process parameters')


def _startup_problem(argv, own_names) -> str | None:
    problem = check_parameter_files(argv)
    if problem:
        return problem
    unknown = unknown_sections(argv, GRAPH_NODE_NAMES + tuple(own_names))
    if unknown:
        path, key = unknown[0]
        from elbow_common.params import close_match
        return (f'{path}: section {key!r} names no node of the elbow graph'
                f'{close_match(key.rsplit("/", 1)[-1], GRAPH_NODE_NAMES)}')
    return None


def run(node_factory: Callable[[], ElbowNode], argv=None) -> int:
    """``main`` of a process running one node (``ros2 run <pkg> <node>``)."""
    return _run([node_factory], argv, composed=False)


def run_composed(node_factories: Sequence[Callable[..., ElbowNode]], argv=None) -> int:
    """``main`` of the container: every node of ``node_factories`` in this one process,
    on one executor, still talking over DDS topics. The container's own node
    (``elbow_container``) holds the process parameters (executor, scheduling)."""
    return _run(list(node_factories), argv, composed=True)


def loop_cycle(nodes) -> CyclePacer | None:
    """The pacer of the loop's cycle among ``nodes``' timers the main loop took over (a
    driver's sensor tick), or None."""
    return next((timer.pacer for node in nodes for timer in node.node_timers
                 if timer.is_cycle and timer.paced_by_main_loop), None)


def take_over_timers(nodes, pacing: str) -> list[CyclePacer]:
    """The main loop's pacers of the nodes' timers (``NodeTimer.take_over``) for
    ``timer_pacing`` main_loop; none for ros_timer, and none of a node under use_sim_time
    (its timers follow /clock, which only rclpy's can)."""
    if pacing != 'main_loop':
        return []
    return [timer.take_over() for node in nodes if not node.get_clock().ros_time_is_active
            for timer in node.node_timers if timer.can_take_over]


@contextlib.contextmanager
def teardown_bound(seconds: float):
    """Bound a teardown: a process still inside the block ``seconds`` later prints every
    thread's stack on its real stderr and exits 1. faulthandler's watchdog is a C thread, so
    it fires even when the stuck call holds the GIL, where neither a Python timer nor Ctrl-C
    can run (a DDS participant's teardown can deadlock so: docs/safety.md). One per process:
    it replaces any faulthandler timer armed before and cancels it at the end. Yields
    whether it is armed: not where stderr has no file descriptor (a test capturing it)."""
    try:
        faulthandler.dump_traceback_later(seconds, exit=True, file=sys.__stderr__)
        armed = True
    except (AttributeError, OSError, ValueError):  # io.UnsupportedOperation is an OSError
        armed = False
    try:
        yield armed
    finally:
        if armed:
            faulthandler.cancel_dump_traceback_later()


def _run(factories, argv, composed: bool) -> int:
    argv = sys.argv if argv is None else argv
    label = 'elbow_container' if composed else getattr(factories[0], 'node_name', 'elbow')
    own = [node_identity(argv, getattr(f, 'node_name', label))[0] for f in factories] + [label]
    # rcl's own parse errors come with a C log line and a traceback: check files first
    problem = _startup_problem(argv, own)
    if problem is None:
        try:
            context = init(argv)
        except RuntimeError as exc:  # rclpy's RCLError: arguments rcl could not parse
            problem = str(exc).split(', at /')[0].replace('\n', ' ')
    if problem is not None:
        print(f'{label}: error: {problem}', file=sys.stderr)
        return 2
    stop = StopSignals().__enter__()  # held until the process ends
    nodes: list[ElbowNode] = []
    executor = None
    scheduling = None
    current = label  # the node being built, to name it in a start-up error
    try:
        try:
            realtime.check_scheduling(_process_values(argv, label))  # before any node runs
            if composed:
                nodes.append(_ContainerNode())
            for factory in factories:
                current = getattr(factory, 'node_name', label)
                nodes.append(factory(standalone=False) if composed else factory())
            current = label
            process = nodes[0].params
        except (ConfigError, OSError, ValueError) as exc:
            print(f'{current}: error: {exc}', file=sys.stderr)
            return 2
        pacers = take_over_timers(nodes, process['timer_pacing'])
        executor = _executor(process['executor'], context)
        for node in nodes:
            executor.add_node(node)
        try:
            scheduling = realtime.Scheduling(process)
            scheduling.apply()
        except ConfigError as exc:
            print(f'{label}: error: {exc}', file=sys.stderr)
            return 2
        # spin in the executor's own loop (C++ for the EventsExecutor) until the next timer is
        # due (TimerSchedule), and at least every IDLE_SLICE_S to look at the stop flag: one
        # spin_once per event from Python costs ~15 us each. A spin whose deadline is past
        # still runs every event queued, then returns: no timer starves the subscriptions.
        # Both executors raise ExternalShutdownException once the context is shut down; the
        # context's shutdown callback ends the loop where a spin returns without looking.
        # Everything the nodes allocated to start (imports, the model, ~60k objects) lives as
        # long as the process: frozen, a full collection no longer walks it (one took 37 ms
        # in a 1 kHz plant_sim_node, measured: docs/performance.md).
        gc.freeze()
        never = Future()
        context.on_shutdown(never.cancel)
        schedule = TimerSchedule(pacers, loop_cycle(nodes))
        if schedule.cycle is not None:  # reports out of the chain and out of the next tick
            for node in nodes:
                node.idle_work = schedule.defer
        monotonic = time.monotonic  # the pacers' clock
        while not stop and not never.cancelled():
            timeout = min(IDLE_SLICE_S, max(0.0, schedule.next_wake() - monotonic()))
            try:
                executor.spin_until_future_complete(never, timeout_sec=timeout)
                schedule.run_due(monotonic())
            except ExternalShutdownException:
                break
        return 0
    finally:
        with teardown_bound(SHUTDOWN_WATCHDOG_S):
            if scheduling is not None:
                scheduling.release()
            for node in reversed(nodes):  # last words (valves closed) while all can publish
                if context.ok():
                    node.close()
            if executor is not None:  # no callback runs into a node being destroyed
                executor.shutdown(timeout_sec=1.0)
            for node in reversed(nodes):
                node.destroy_node()
            rclpy.try_shutdown(context=context)
