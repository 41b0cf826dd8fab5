"""The periodic callbacks of a process's main loop: a fixed period on the monotonic clock,
with rcl timers' catch-up rule. No ROS import: ``elbow_common.node_main`` drives them between
executor spins, tests drive them with their own clock.

Why the main loop keeps the nodes' timers and not rclpy: under
rclpy.experimental.EventsExecutor a timer is watched by a thread of its own, which wakes at
the deadline, hands the callback to the executor thread and wakes again once it has run
(the thread of a 1 kHz timer woke 2,850 times a second, measured: docs/performance.md).
The main loop instead waits in the executor itself until the next deadline and runs the
callback on the executor thread: one wake-up per expiry.
ros2_control's controller manager keeps its read/update/write loop on a clock of its own
for the same reason.
"""

from __future__ import annotations

import collections
import math
import time
from typing import Callable


class CyclePacer:
    """Calls ``callback`` once per ``period_s``, on a grid that starts one period after
    construction. A call that comes late does not shift the grid; when whole periods were
    missed they are skipped, not made up (``skipped`` counts them), as an rcl timer does."""

    def __init__(self, period_s: float, callback: Callable[[], None],
                 monotonic: Callable[[], float] = time.monotonic):
        if not period_s > 0.0:
            raise ValueError(f'cycle period must be > 0 s, got {period_s!r}')
        self.period_s = float(period_s)
        self.callback = callback
        self._monotonic = monotonic
        #: when the next call is due [s, on ``monotonic``]
        self.next_due = monotonic() + self.period_s
        self.skipped = 0

    def set_period(self, period_s: float) -> None:
        """A new period, from the next call on (the one due keeps its time), as rcl's."""
        if not period_s > 0.0:
            raise ValueError(f'cycle period must be > 0 s, got {period_s!r}')
        self.period_s = float(period_s)

    def wait_s(self) -> float:
        """Seconds until the next call is due (0 when it is due now)."""
        return max(0.0, self.next_due - self._monotonic())

    def run_if_due(self, now: float | None = None) -> bool:
        """Call the callback if its time has come (``now``: the clock read by the caller);
        True if it was called."""
        if now is None:
            now = self._monotonic()
        if now < self.next_due:
            return False
        missed = int((now - self.next_due) // self.period_s)
        self.skipped += missed
        self.next_due += (missed + 1) * self.period_s
        self.callback()
        return True


class TimerSchedule:
    """The pacers of one process's main loop: when to wake, and what to run then (every
    pacer due, the fastest first). The fastest is the cycle (a driver's sensor tick, the
    loop's clock); each slower one is moved, once, to half a cycle after a tick: it then
    runs in the idle time after the cycle's work, never just before a tick, where it would
    make that tick late (measured: the late ticks lined up on a 100 Hz timer's phase).

    Work that may wait but is long (a node's report: its graph reads, its windows' quantiles,
    0.2-0.9 ms each in a 1 kHz process) is ``defer``-red to the loop's cycle, when it has one
    (a driver's sensor tick): one job per cycle, in the second half of it, after the cycle's
    own work. Run at the end of a node's callback instead, a report delayed the next node of
    the chain in the same thread, and overran into the next tick: about half the late ticks
    of the composed loop (measured: docs/performance.md).

    Tried and left out: running the slower pacers in the cycle's idle time by draining the
    executor after each tick (a second spin per cycle), measured no better
    (docs/performance.md)."""

    #: a deferred job starts only with at least this share of a cycle left before the next
    #: tick (at half a cycle after the tick less the loop's wake-up delay); later, it waits
    #: for the next cycle
    IDLE_ROOM = 0.3
    #: a loop that found no room for this many cycles in a row (overloaded: its chain runs
    #: into the second half) runs the next job anyway: late reports, never none
    MAX_SLOTS_LOST = 20

    def __init__(self, pacers: list[CyclePacer], cycle: CyclePacer | None = None):
        self.pacers = sorted(pacers, key=lambda pacer: pacer.period_s)
        if self.pacers:
            fastest = self.pacers[0]
            half = fastest.period_s / 2
            for pacer in self.pacers[1:]:
                phase = (pacer.next_due - fastest.next_due) % fastest.period_s
                pacer.next_due += (half - phase) % fastest.period_s  # later by < one cycle
        if cycle is not None and cycle not in self.pacers:
            raise ValueError('the cycle must be one of the pacers')
        #: the loop's cycle (None: the process has none, deferred work runs at once)
        self.cycle = cycle
        self._jobs: collections.deque[Callable[[], None]] = collections.deque()
        self._slot_taken = -math.inf  # the tick (its next_due) whose idle half is used
        self._slots_lost = 0  # idle halves in a row with too little room for a job

    def defer(self, job: Callable[[], None]) -> None:
        """Run ``job`` in a cycle's idle half, one job per cycle, in the order given; at once
        if the loop has no cycle."""
        if self.cycle is None:
            job()
        else:
            self._jobs.append(job)

    @property
    def deferred(self) -> int:
        """Jobs waiting for a cycle's idle half."""
        return len(self._jobs)

    def _idle_half(self) -> float:
        """When the next idle half not yet used begins [s, monotonic]."""
        cycle = self.cycle
        start = cycle.next_due - cycle.period_s / 2
        return start + cycle.period_s if self._slot_taken == cycle.next_due else start

    def next_wake(self) -> float:
        """When the loop must wake next [s, monotonic]; inf with nothing to pace."""
        wake = min([pacer.next_due for pacer in self.pacers], default=math.inf)
        return min(wake, self._idle_half()) if self._jobs else wake

    def run_due(self, now: float) -> int:
        """Run every pacer due at ``now``, then a deferred job if this is a cycle's idle
        half; how many ran (pacers and job)."""
        ran = 0
        for pacer in self.pacers:
            ran += pacer.run_if_due(now)
        cycle = self.cycle
        if self._jobs and now >= self._idle_half() and self._slot_taken != cycle.next_due:
            self._slot_taken = cycle.next_due  # this cycle's idle half: used or lost
            if (cycle.wait_s() >= self.IDLE_ROOM * cycle.period_s
                    or self._slots_lost + 1 >= self.MAX_SLOTS_LOST):
                self._slots_lost = 0
                self._jobs.popleft()()
                ran += 1
            else:
                self._slots_lost += 1
        return ran
