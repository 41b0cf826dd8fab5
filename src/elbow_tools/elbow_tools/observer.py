"""The graph seen (and driven) from outside: one rclpy node in a context of its own.

Every tool and graph test watches the elbow through an ``Observer``: the main job and its
recorder, ``elbow topic``/``record``, the benchmark, the conformance suite, the graph
tests. It joins with the nodes' Fast DDS profile (so a stopped observer can never block a
node's publish), spins on a background thread, and offers what they all need: extra nodes
(a second commander), waiting for topics, Trigger and parameter services, and a log of
/diagnostics per node.

    with Observer('elbow_job') as obs:
        obs.wait_for_topics({'/piston_lengths': (1, 1)}, timeout=30)
        reply = obs.call_trigger('/reference_node/start')
"""

from __future__ import annotations

import math
import os
import threading
import time
from typing import Callable

from elbow_common.status import level_of


class DiagnosticsLog:
    """Every /diagnostics status an observer received: (arrival time [s, time.time()], status)
    per node name, with waits on them; ``stamped`` adds the stamp the node gave its report
    (the DiagnosticArray header: the node's own clock)."""

    def __init__(self):
        self._cond = threading.Condition()
        self._by_node: dict[str, list] = {}
        self._stamps: dict[str, list[float]] = {}  # same index as _by_node

    def add(self, msg) -> None:
        now = time.time()
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._cond:
            for status in msg.status:
                self._by_node.setdefault(status.name, []).append((now, status))
                self._stamps.setdefault(status.name, []).append(stamp)
            self._cond.notify_all()

    def stamped(self, node: str, since: float = -math.inf, until: float = math.inf) -> list:
        """(arrival, report stamp [s], status) of ``node``'s reports arriving in [since, until]."""
        with self._cond:
            return [(t, stamp, s) for (t, s), stamp in zip(self._by_node.get(node, []),
                                                           self._stamps.get(node, []))
                    if since <= t <= until]

    def of(self, node: str, since: float = -math.inf, until: float = math.inf) -> list:
        with self._cond:
            return [(t, s) for t, s in self._by_node.get(node, []) if since <= t <= until]

    def values_of(self, node: str, since: float = -math.inf, until: float = math.inf) -> list[tuple[float, dict]]:
        return [(t, status_values(s)) for t, s in self.of(node, since, until)]

    def latest(self, node: str, before: float = math.inf):
        items = self.of(node, until=before)
        return items[-1] if items else None

    def wait(self, node: str, predicate: Callable = lambda s: True, after: float = -math.inf,
             timeout: float = 10.0):
        """The first status of ``node`` arriving after ``after`` with ``predicate(status)``:
        (t, status), or None after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        with self._cond:
            seen = 0
            while True:
                items = self._by_node.get(node, [])
                for t, s in items[seen:]:
                    if t >= after and predicate(s):
                        return t, s
                seen = len(items)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._cond.wait(min(remaining, 0.2))

    def clear(self) -> None:
        with self._cond:
            self._by_node.clear()
            self._stamps.clear()


def status_values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


class Observer:
    """See the module docstring. ``executor``: 'single_threaded' (default) or 'events' (a
    fraction of the CPU per message: for observers of 1 kHz topics that must not load the
    machine they measure)."""

    def __init__(self, name: str = 'elbow_observer', *, executor: str = 'single_threaded',
                 diagnostics: bool = True, rosout: bool = True):
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from elbow_common.dds import use_dds_profile
        self._rclpy = rclpy
        use_dds_profile()
        self.context = rclpy.Context()
        rclpy.init(args=[name], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'{name}_{os.getpid()}', context=self.context,
                                      enable_rosout=rosout, start_parameter_services=False)
        if executor == 'events':
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        else:
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._extra = []
        self.diagnostics = DiagnosticsLog()
        if diagnostics:
            from diagnostic_msgs.msg import DiagnosticArray
            self.node.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.add, 100)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=f'{name}-spin', daemon=True)
        self._thread.start()

    def _spin(self):
        # short slices: EventsExecutor.spin() would hold the GIL and ignore shutdown
        try:
            while not self._stop.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=0.02)
        except Exception:  # the context went down under us at exit
            if not self._stop.is_set():
                raise

    # ---------------------------------------------------------------- nodes
    def extra_node(self, name: str):
        """Another node in this context, spun too (e.g. a second commander)."""
        node = self._rclpy.create_node(f'{name}_{os.getpid()}', context=self.context,
                                       enable_rosout=False, start_parameter_services=False)
        self._extra.append(node)
        self.executor.add_node(node)
        return node

    def drop(self, node) -> None:
        self._extra.remove(node)
        self.executor.remove_node(node)
        node.destroy_node()

    def now(self) -> float:
        """ROS time [s] (the nodes' stamps are on it)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    # ---------------------------------------------------------------- the graph
    def wait_for_topics(self, topics: dict[str, tuple[int, int]], timeout: float = 30.0,
                        abort: Callable[[], str | None] = lambda: None) -> dict:
        """Until every topic has at least (publishers, subscribers) endpoints; the counts
        seen, or TimeoutError naming what was missing (RuntimeError as soon as ``abort()``
        says why waiting is pointless)."""
        deadline = time.monotonic() + timeout
        while True:
            counts = {t: (self.node.count_publishers(t), self.node.count_subscribers(t)) for t in topics}
            missing = {t: c for t, c in counts.items() if c[0] < topics[t][0] or c[1] < topics[t][1]}
            if not missing:
                return counts
            why = abort()
            if why:
                raise RuntimeError(why)
            if time.monotonic() > deadline:
                raise TimeoutError('graph not connected after %.0f s: %s' % (timeout, ', '.join(
                    f'{t} has {c[0]} publisher(s)/{c[1]} subscriber(s), needs {topics[t][0]}/{topics[t][1]}'
                    for t, c in missing.items())))
            time.sleep(0.05)

    def wait_until(self, predicate: Callable[[], object], timeout: float, what: str,
                   abort: Callable[[], str | None] = lambda: None):
        """Until ``predicate()`` is truthy (its value); TimeoutError naming ``what``, or
        RuntimeError as soon as ``abort()`` says why waiting is pointless."""
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            why = abort()
            if why:
                raise RuntimeError(f'{what}: {why}')
            if time.monotonic() > deadline:
                raise TimeoutError(f'{what}: not within {timeout:.0f} s')
            time.sleep(0.02)

    def wait_for_services(self, services: list[str], timeout: float = 10.0) -> dict[str, bool]:
        """Until every service is on the graph (or ``timeout`` s): {service: present}."""
        deadline = time.monotonic() + timeout
        while True:
            present = {name for name, _ in self.node.get_service_names_and_types()}
            found = {s: s in present for s in services}
            if all(found.values()) or time.monotonic() > deadline:
                return found
            time.sleep(0.05)

    # ---------------------------------------------------------------- services
    def _call(self, srv_type, service: str, request, timeout: float):
        client = self.node.create_client(srv_type, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f'service {service} did not appear within {timeout:.0f} s')
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done():
                if time.monotonic() > deadline:
                    raise TimeoutError(f'service {service} did not answer within {timeout:.0f} s')
                time.sleep(0.005)
            return future.result()
        finally:
            self.node.destroy_client(client)

    def call_trigger(self, service: str, timeout: float = 10.0):
        """Call a std_srvs/Trigger service; its response."""
        from std_srvs.srv import Trigger
        return self._call(Trigger, service, Trigger.Request(), timeout)

    def get_parameters(self, node: str, names: list[str], timeout: float = 10.0) -> dict:
        """{name: value} of ``node``'s parameters (names it does not have are left out)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        reply = self._call(GetParameters, f'{node}/get_parameters', GetParameters.Request(names=names),
                           timeout)
        out = {}
        for name, value in zip(names, reply.values):
            if value.type:  # PARAMETER_NOT_SET = 0
                out[name] = parameter_value_to_python(value)
        return out

    def set_parameters(self, node: str, values: dict, timeout: float = 10.0) -> list:
        """Set ``values`` on ``node``; the SetParametersResult of each."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        request = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                    for k, v in values.items()])
        return list(self._call(SetParameters, f'{node}/set_parameters', request, timeout).results)

    # ---------------------------------------------------------------- end
    #: the longest close() may take [s] before the process prints every thread's stack and
    #: exits 1 (``node_main.teardown_bound``): Fast DDS 3.2 can deadlock a participant when a
    #: remote endpoint goes away (eProsima/Fast-DDS#6502, docs/safety.md), and its teardown
    #: then waits forever holding the GIL: no Ctrl-C, no Python timer ends it
    CLOSE_BOUND_S = 20.0

    def close(self) -> None:
        from elbow_common.node_main import teardown_bound
        with teardown_bound(self.CLOSE_BOUND_S):
            self._stop.set()
            self._thread.join(timeout=2.0)
            for node in list(self._extra):
                self.drop(node)
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            self._rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> 'Observer':
        return self

    def __exit__(self, *exc):
        self.close()


def level(status) -> int:
    """A DiagnosticStatus level as an int."""
    return level_of(status.level)
