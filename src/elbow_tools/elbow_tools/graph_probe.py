"""Small rclpy helpers for tools and tests that watch the elbow graph from outside."""

from __future__ import annotations

import time

import rclpy
from std_srvs.srv import Trigger


def wait_for_topics(node, topics: dict[str, tuple[int, int]], timeout: float = 20.0,
                    spin: bool = False) -> dict[str, tuple[int, int]]:
    """Wait until every ``topic`` has at least (publishers, subscribers) endpoints.

    Returns the counts seen; raises TimeoutError naming what was missing. The graph
    cache is filled by the node's own discovery, so no spinning is needed unless
    ``spin`` (for a node nobody else spins).
    """
    deadline = time.monotonic() + timeout
    while True:
        counts = {t: (node.count_publishers(t), node.count_subscribers(t)) for t in topics}
        missing = {t: c for t, c in counts.items()
                   if c[0] < topics[t][0] or c[1] < topics[t][1]}
        if not missing:
            return counts
        if time.monotonic() > deadline:
            raise TimeoutError('graph not connected after %.0f s: %s' % (timeout, ', '.join(
                f'{t} has {c[0]} publisher(s)/{c[1]} subscriber(s), needs {topics[t][0]}/{topics[t][1]}'
                for t, c in missing.items())))
        if spin:
            rclpy.spin_once(node, timeout_sec=0.05)
        else:
            time.sleep(0.05)


def call_trigger(node, service: str, timeout: float = 10.0) -> Trigger.Response:
    """Call a std_srvs/Trigger service and return its response (node spun elsewhere)."""
    client = node.create_client(Trigger, service)
    try:
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f'service {service} did not appear within {timeout:.0f} s')
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise TimeoutError(f'service {service} did not answer within {timeout:.0f} s')
            time.sleep(0.01)
        return future.result()
    finally:
        node.destroy_client(client)
