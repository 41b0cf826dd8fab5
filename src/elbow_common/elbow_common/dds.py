"""The DDS side every elbow process shares: the nodes' Fast DDS profile, and publisher
identity (GIDs) for the single-source rule (``elbow_common.sources``)."""

from __future__ import annotations

import inspect
import os
from pathlib import Path

from rclpy.node import Node

from elbow_common.sources import UNKNOWN, Publisher

# DDS participant profile of every node: 2 s discovery lease, user data over UDP only (the file says why)
FASTDDS_PROFILE = Path(__file__).resolve().parent / 'data' / 'fastdds_profile.xml'
GID_BYTES = 16  # rmw_gid_t as Fast DDS fills it: GUID prefix (12) + entity id (4)


def use_dds_profile() -> None:
    """Give this process's DDS participants the elbow profile (``FASTDDS_PROFILE``) unless
    the environment names a profile file already (a user's own file wins).

    Call it before the process's first ``rclpy.init``: Fast DDS reads the file once. Every
    elbow process does, nodes and tools alike: a crashed process's endpoints then leave
    the graph within 2 s, not Fast DDS's default 20 s, and no process can block another's
    ``publish()`` for 1 s by stopping while it holds a shared-memory port's lock (a
    stopped ``ros2 topic echo`` included).
    """
    profile = os.environ.setdefault('FASTDDS_DEFAULT_PROFILES_FILE', str(FASTDDS_PROFILE))
    if _fast_dds_2():  # Jazzy's fastrtps 2.14 reads the file from this name only
        os.environ.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', profile)


def _fast_dds_2() -> bool:
    """Fast DDS 2.x (package fastrtps: Jazzy), not 3.x (package fastdds: Kilted), which
    warns that the old variable is deprecated when it is set."""
    from ament_index_python.resources import has_resource
    return has_resource('packages', 'fastrtps') and not has_resource('packages', 'fastdds')


def gid_key(gid) -> bytes:
    """A GID from message info or from the graph (bytes or a list of ints) as one key."""
    return bytes(gid)[:GID_BYTES]


def publishers_on(node: Node, topic: str) -> list[Publisher]:
    """Every publisher on ``topic`` (resolved against ``node``'s namespace), by GID."""
    out = []
    for info in node.get_publishers_info_by_topic(node.resolve_topic_name(topic)):
        namespace = info.node_namespace.rstrip('/')
        out.append(Publisher(gid_key(info.endpoint_gid), f'{namespace}/{info.node_name}'))
    return out


class WithInfo:
    """A subscription callback that is handed (message, message info) under every executor.

    rclpy gives a callback that takes two arguments the message info (its public API).
    rclpy.experimental.EventsExecutor, in the releases we run (Kilted 9.1.2, Jazzy 7.1.6),
    hands such a callback the (message, info) tuple as ONE argument, where the other
    executors pass two (a plain two-argument callback fails there, in C++:
    ``SystemError: null argument to internal routine``). ``__signature__`` tells rclpy we
    take two; ``__call__`` accepts either form, so the same subscription works under both
    executors (tests/elbow_common: both are exercised).
    """

    __signature__ = inspect.Signature([
        inspect.Parameter('message', inspect.Parameter.POSITIONAL_ONLY),
        inspect.Parameter('info', inspect.Parameter.POSITIONAL_ONLY)])

    def __init__(self, callback):
        self._callback = callback

    def __call__(self, *args):
        message, info = args if len(args) == 2 else args[0]
        self._callback(message, info)


class _WithSource(WithInfo):
    """A subscription callback that is handed (message, publisher GID, writer sequence
    number) for every sample; the 1 kHz path, so it unpacks the info itself."""

    def __call__(self, *args):
        message, info = args if len(args) == 2 else args[0]
        gid = info.get('publisher_gid') if info else None
        self._callback(message, gid_key(gid['data']) if gid else UNKNOWN,
                       info.get('publication_sequence_number') if info else None)


class Presigned:
    """A timer callback with its signature worked out once.

    rclpy looks at a timer callback's signature at every call, to hand it a TimerInfo if it
    asks for one (rclpy.executors._take_timer; Kilted's EventsExecutor the same from C++).
    ``inspect.signature`` of a bound method costs about 60 us here: at 1 kHz, 6 % of a core
    for nothing. With ``__signature__`` (no parameters) it is a lookup (about 7 us)."""

    __signature__ = inspect.Signature()
    __slots__ = ('callback',)

    def __init__(self, callback):
        self.callback = callback

    def __call__(self):
        self.callback()


def subscribe_with_source(node: Node, msg_type, topic: str, callback, qos, *, raw: bool = False):
    """``node.create_subscription`` whose ``callback(message, gid, sequence)`` also gets the
    GID of the publisher that sent each sample (``sources.UNKNOWN`` where the middleware does
    not say: rclpy 7.1.6, Jazzy) and the writer's sequence number of the sample."""
    return node.create_subscription(msg_type, topic, _WithSource(callback), qos, raw=raw)
