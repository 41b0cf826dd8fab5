"""Helpers for the elbow packages' own tests (and a driver author's): DDS isolation and
in-process node tests that spin once per message, never against a wall-clock deadline.

    from elbow_common.testing import isolate_dds, InProcess
    isolate_dds()                               # before rclpy.init, once per test session
    with InProcess(['--ros-args', '-p', 'kp:=300']) as ros:
        node = ros.add(ControllerNode())
        probe = ros.probe()                    # a plain rclpy node to publish / subscribe with
        ...
        ros.spin_until(lambda: received, what='a duty cycle')

``spin_until`` spins one callback at a time until the condition holds; its bound
(``max_spins`` callbacks, and a generous wall-clock cap that only turns a hang into a clear
failure) is never the assertion: the tests assert what arrived, not when.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from typing import Callable, Sequence

SPIN_CAP_S = 60.0  # only a hung test ends here; no behaviour is judged against it


def isolate_dds(domain_id: int | None = None) -> int:
    """Give this test process its own ROS domain (from its pid unless given; 1..100 keep
    Fast DDS's port formula valid, 0 is a user's default) and keep discovery on this host,
    with the nodes' DDS profile. Subprocesses inherit all three. Returns the domain."""
    from elbow_common.dds import use_dds_profile
    if domain_id is None:
        domain_id = int(os.environ.get('ELBOW_TEST_DOMAIN_ID', 1 + os.getpid() % 100))
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.pop('ROS_STATIC_PEERS', None)
    use_dds_profile()
    return domain_id


class InProcess:
    """An rclpy context with ``args``, the nodes under test, probe nodes, and one executor."""

    def __init__(self, args: Sequence[str] = (), executor: str = 'single_threaded'):
        self.args = ['elbow_test', *args]
        self.executor_kind = executor
        self.nodes = []

    def __enter__(self) -> 'InProcess':
        import rclpy

        from elbow_common import node_main
        self.context = rclpy.Context()
        node_main.init(self.args, context=self.context)
        if self.executor_kind == 'events':
            from rclpy.experimental import EventsExecutor
            self.executor = EventsExecutor(context=self.context)
        else:
            from rclpy.executors import SingleThreadedExecutor
            self.executor = SingleThreadedExecutor(context=self.context)
        return self

    def add(self, node):
        """Spin ``node`` with the others (created with this context, see ``node_kwargs``)."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def probe(self, name: str = 'elbow_test_probe'):
        """A plain rclpy node in this context (no elbow parameters)."""
        import rclpy
        return self.add(rclpy.create_node(name, context=self.context,
                                          start_parameter_services=False))

    def spin_once(self, timeout_s: float = 0.05) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def call(self, node, srv_type, service: str, request):
        """``request`` to ``service`` from ``node`` (a probe of this context), spinning one
        callback at a time until the answer is there; returns it."""
        client = node.create_client(srv_type, service)
        try:
            self.spin_until(client.service_is_ready, what=f'{service} ready')
            future = client.call_async(request)
            self.spin_until(future.done, what=f'{service} answered')
            return future.result()
        finally:
            node.destroy_client(client)

    def spin_until(self, condition: Callable[[], object], what: str = 'the condition',
                   max_spins: int = 100000):
        """Spin one callback at a time until ``condition()`` is truthy; returns its value."""
        deadline = time.monotonic() + SPIN_CAP_S
        for _ in range(max_spins):
            value = condition()
            if value:
                return value
            if time.monotonic() > deadline:
                break
            self.spin_once()
        raise AssertionError(f'{what} never happened ({max_spins} spins or {SPIN_CAP_S:.0f} s)')

    def spin_for(self, spins: int) -> None:
        """Spin ``spins`` callbacks (e.g. to let a matched subscription deliver)."""
        for _ in range(spins):
            self.spin_once(0.01)

    def __exit__(self, *exc):
        import rclpy
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=self.context)


def dds_receive_threads(pid: int) -> list[str]:
    """Fast DDS's receive threads of process ``pid``, by name: ``dds.udp.<port>`` per UDP
    locator it listens on, ``dds.shm.<port>`` per shared-memory port it opened."""
    names = []
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            names.append((task / 'comm').read_text().strip())
        except FileNotFoundError:  # the thread ended meanwhile
            pass
    return sorted(n for n in names if re.fullmatch(r'dds\.(udp|shm)\.\d+', n))
