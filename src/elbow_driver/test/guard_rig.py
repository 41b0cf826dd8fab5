"""A CommandGuard on a FakeClock with a fake publisher graph, for the guard's tests."""

from __future__ import annotations

from elbow_common.clock import FakeClock
from elbow_common.params import defaults
from elbow_common.sources import Publisher
from elbow_common.stamps import split_ns
from elbow_driver.command_guard import CommandGuard, guard_params

PERIOD = 0.001
LIMITS = defaults(guard_params())  # command_timeout_s 0.05, max_stamp_age_s 0.1, lead 0.01
TIMEOUT, MAX_AGE, MAX_LEAD = (LIMITS[k] for k in ('command_timeout_s', 'max_stamp_age_s',
                                                  'max_stamp_lead_s'))

CONTROLLER = Publisher(bytes(range(16)), '/controller_node')
ROGUE = Publisher(bytes(range(100, 116)), '/controller_node')  # spoofs the controller's name
OTHER = Publisher(bytes(range(200, 216)), '/elbow_tool')


class Rig:
    """``guard`` with ``clock`` and ``graph`` (the publishers of duty_cycles) under test control."""

    def __init__(self, graph=(CONTROLLER,), limits=None):
        self.clock = FakeClock()
        self.graph = list(graph)
        self.guard = CommandGuard(PERIOD, dict(limits or LIMITS), self.clock, lambda: list(self.graph))
        self.last_sample: tuple[int, int] | None = None

    def stamp(self, offset_s: float = 0.0) -> tuple[int, int]:
        """(sec, nanosec) of the stamp clock now + ``offset_s``."""
        return split_ns(round((self.clock.stamp_now() + offset_s) * 1e9))

    def send(self, f1: float, f2: float, offset_s: float = 0.0, source: Publisher = CONTROLLER,
             stamp: tuple[int, int] | None = None) -> str | None:
        sec, nanosec = stamp if stamp is not None else self.stamp(offset_s)
        return self.guard.on_command(source.gid, sec, nanosec, f1, f2)

    def tick(self, dt: float = PERIOD) -> tuple[float, float]:
        """Advance ``dt``, run the sensor tick and publish its sample; the duty in force."""
        self.clock.advance(dt)
        command, _ = self.guard.on_tick()
        self.last_sample = self.stamp()
        self.guard.sample_published(*self.last_sample)
        return command

    def answer(self, f1: float = 0.2, f2: float = -0.1, source: Publisher = CONTROLLER):
        """A command answering the last published sample (the controller's normal reply)."""
        return self.send(f1, f2, stamp=self.last_sample, source=source)

    def open(self, f1: float = 0.3, f2: float = -0.2) -> None:
        """Tick once and answer it 0.3 ms later: the valves open (asserted). A command sent
        stamped 'now' after this is newer than that answer."""
        self.tick()
        self.clock.advance(0.0003)
        assert self.answer(f1, f2) is None and self.guard.command == (f1, f2)
