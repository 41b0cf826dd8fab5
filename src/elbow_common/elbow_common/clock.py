"""The clocks the ROS-free cores run on, injected so tests drive time.

A core never reads time itself. It is given a ``Clock``: ``stamp_now()`` in the time base
of message stamps (ROS time: the system clock, or /clock under use_sim_time) and
``monotonic()`` for its timeouts and cycle accounting (never jumps). Nodes pass
``NodeClock`` (elbow_common.node_main); tests pass ``FakeClock`` and advance it.
"""

from __future__ import annotations

import time


class SystemClock:
    """Wall-clock stamps and the OS monotonic clock (what a node without sim time uses)."""

    @staticmethod
    def stamp_now() -> float:
        return time.time()

    @staticmethod
    def monotonic() -> float:
        return time.monotonic()


class FakeClock:
    """A clock that moves only when told: ``advance(dt)`` moves both time bases by ``dt``."""

    def __init__(self, stamp: float = 1_000_000.0, monotonic: float = 100.0):
        self._stamp = float(stamp)
        self._monotonic = float(monotonic)

    def stamp_now(self) -> float:
        return self._stamp

    def monotonic(self) -> float:
        return self._monotonic

    def advance(self, dt: float) -> None:
        if not dt >= 0.0:
            raise ValueError(f'a clock only moves forward; got dt={dt!r}')
        self._stamp += dt
        self._monotonic += dt
