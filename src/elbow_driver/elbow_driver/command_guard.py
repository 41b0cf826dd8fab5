"""The driver side of the hardware-driver contract: which duty cycles reach the valves.
No ROS import; the clock is injected, so tests drive time (elbow_driver/test).

A driver (plant_sim_node, or a driver for the real arm built on ``elbow_driver.DriverNode``)
hands every received command to ``CommandGuard.on_command`` and asks it, at every sensor
tick, what to apply (``on_tick``). The guard closes the valves (f = 0: the rods hold):

* at start-up, until the first valid command;
* on any refused command: not finite, outside [-1, 1], a malformed stamp, stamped in the
  future or too old, not newer than the last one, undecodable. A refused command leaves no
  trace in the stamp history. A closing command (f = 0, 0) is never refused for its order
  and never becomes the newest stamp, so the controller's watchdog zero, stamped 'now',
  cannot make the next real command (stamped with an older sample) look out of order;
* at the first sensor tick more than ``command_timeout_s`` after the last valid command;
* when a second commander is heard (``SourceGuard``, by DDS publisher GID), latched until
  ``reset`` is called with only one publisher left;
* while an emergency stop is latched, until ``reset``;
* on a sensor reading that is not two finite numbers (it is not published).

While an emergency stop or a commander conflict is latched, its reason stays the one
reported: nothing refused meanwhile (or a timeout) replaces it.

It also counts the control cycles that did not close in time, each once: its sensor tick
was late (more than 1.5 periods after the previous one), or no valid command answering its
sample (same stamp) came before the next tick.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Callable, Sequence

from elbow_common.latency import LatencyWindow
from elbow_common.params import Param
from elbow_common.hazards import MAX_ROD_SPEED_M_S, travel_mm
from elbow_common.sources import Publisher, SourceGuard
from elbow_common.stamps import StampGuard, stamp_params, stamp_seconds
from elbow_common.status import ERROR, OK, WARN

LATE_TICK_PERIODS = 1.5  # a sensor tick this many periods after the previous one is late
CONFLICT_REASONS = ('second_source', 'source_conflict')


def guard_params() -> list[Param]:
    """The command guard's parameters (every driver declares them)."""
    return [
        Param('command_timeout_s', 0.05, 'with no valid command for this long the valves close, '
              'at the next sensor tick [s]; safety limit: at full duty the rods travel up to '
              f'{MAX_ROD_SPEED_M_S * 1e3:.0f} mm/s x (this + one sample period): '
              f'{travel_mm(0.051):.1f} mm at 0.05 s, {travel_mm(0.101):.1f} mm at the 0.1 s maximum',
              (0.005, 0.1), tighten_only=True),
    ] + stamp_params('commands')


class CommandGuard:
    """See the module docstring. ``clock`` has ``stamp_now()`` and ``monotonic()``;
    ``publishers()`` lists the publishers of the command topic (the graph, read only on rare
    events: a new source, ``refresh``, ``reset``). ``status`` is (level, message) for the
    driver's diagnostics; ``valves`` the text of its ``valves`` key."""

    def __init__(self, period_s: float, params: dict, clock,
                 publishers: Callable[[], Sequence[Publisher]], stream: str = 'duty_cycles'):
        self.period_s = float(period_s)
        self.command_timeout_s = float(params['command_timeout_s'])
        self._clock = clock
        self._graph = publishers
        self._publishers_seen: Sequence[Publisher] = ()
        self.commanders = SourceGuard(
            stream, StampGuard(params['max_stamp_age_s'], params['max_stamp_lead_s']),
            self._read_graph)
        self.command = (0.0, 0.0)  # what the valves get: closed until a valid command
        self.status = (WARN, 'valves closed: waiting for the first valid command')
        self.closed_reason = 'waiting for the first valid command'
        self.estop_latched = False
        self.rejected: Counter = Counter()  # refused commands by reason
        self.sensor_faults = 0  # readings that were not two finite numbers
        self.latency = LatencyWindow()  # arrival - stamp of every valid command
        self.cycles = self.late_cycles = self.missed_cycles = 0
        self.commands = self.late_commands = 0  # valid commands; of them, later than one period
        self._last_command = -math.inf  # monotonic arrival of the last valid command
        self._timed_out = False
        self._conflict_size = 0  # sources named in the conflict message
        self._last_tick: float | None = None
        self._open_sample: tuple[int, int] | None = None  # (sec, nanosec) of the last sample
        self._open_sample_late = False
        self._answered = False
        self._read_graph()

    def _read_graph(self) -> Sequence[Publisher]:
        self._publishers_seen = tuple(self._graph())
        return self._publishers_seen

    def set_limits(self, params: dict) -> None:
        """Follow run-time changes of the guard's parameters (tighten-only, checked by the node)."""
        self.command_timeout_s = float(params['command_timeout_s'])
        self.commanders.set_stamp_limits(params['max_stamp_age_s'], params['max_stamp_lead_s'])

    # ---------------------------------------------------------------- state
    @property
    def valves_open(self) -> bool:
        return self.command != (0.0, 0.0)

    @property
    def valves(self) -> str:
        """'open', or 'closed (<reason>)'."""
        if self.valves_open:
            return 'open'
        return f'closed ({self.closed_reason or "commanded: f = 0"})'

    @property
    def command_sources(self) -> int:
        """Publishers of the command topic on the graph when it was last read (at every
        ``refresh``, new source and ``reset``): more than 1 is a conflict waiting to happen,
        1 again is when ``reset`` can release a latched one."""
        return len(self._publishers_seen)

    def _close(self, reason: str, level: int = ERROR) -> None:
        self.command = (0.0, 0.0)
        self.closed_reason = reason
        self.status = (level, f'valves closed: {reason}')

    def _standing_reason(self) -> bool:
        """A latched e-stop or commander conflict: nothing replaces its reason."""
        return self.estop_latched or self.commanders.conflict is not None

    def _describe_conflict(self) -> None:
        """Close with the conflict's sources named (the e-stop's reason stays if latched)."""
        self._conflict_size = len(self.commanders.conflict.sources)
        if not self.estop_latched:
            self._close(self.commanders.describe_conflict() + '; call ~/reset once only one is left')

    # ---------------------------------------------------------------- commands
    def on_command(self, source: bytes, sec: int, nanosec: int, f1: float, f2: float,
                   sequence: int | None = None) -> str | None:
        """One received command; None if it is valid (applied, unless a latch holds the
        valves closed), else the reason it was refused (counted in ``rejected``). ``source``
        is the publisher's GID, ``sequence`` the writer's sequence number (SourceGuard)."""
        now_stamp, now_mono = self._clock.stamp_now(), self._clock.monotonic()
        finite = math.isfinite(f1) and math.isfinite(f2)
        in_range = finite and abs(f1) <= 1.0 and abs(f2) <= 1.0
        closing = f1 == 0.0 and f2 == 0.0
        # only a command that will be applied, and opens the valves, becomes the newest stamp
        reason = self.commanders.admit(source, sec, nanosec, now_stamp, now_mono,
                                       advance=in_range and not closing, sequence=sequence)
        if reason == 'out_of_order' and closing:
            reason = None
        if reason is None and not finite:
            reason = 'non_finite_duty'
        elif reason is None and not in_range:
            reason = 'duty_out_of_range'
        if reason:
            self._refuse(reason)
            return reason
        stamp = stamp_seconds(sec, nanosec)
        self.latency.add(now_stamp - stamp)
        self.commands += 1
        if (sec, nanosec) == self._open_sample:
            self._answered = True
        if now_stamp - stamp > self.period_s:  # the next sample went out on the previous duty
            self.late_commands += 1
        self._last_command = now_mono
        self._timed_out = False
        if self.estop_latched:
            return None
        self.command = (f1, f2)
        if self.status[0] != OK:
            self.closed_reason = ''
            self.status = (OK, 'following valid commands')
        return None

    def _refuse(self, reason: str) -> None:
        self.rejected[reason] += 1
        conflict = self.commanders.conflict
        if reason in CONFLICT_REASONS and conflict is not None:
            if len(conflict.sources) != self._conflict_size:  # it began, or one more source
                self._describe_conflict()
        elif not self._standing_reason():
            self._close(f'rejected command ({reason.replace("_", " ")})')

    def on_malformed(self) -> str:
        """A command that could not even be decoded: refused, valves closed."""
        self._refuse('malformed')
        return 'malformed'

    # ---------------------------------------------------------------- the sensor cycle
    def on_tick(self) -> tuple[tuple[float, float], float]:
        """At each sensor tick, before the sensors are read: account the cycle that ends,
        apply the command timeout. Returns (the duty cycles in force now, the time since
        the previous tick [s]; the nominal period on the first tick)."""
        now = self._clock.monotonic()
        dt = self.period_s if self._last_tick is None else now - self._last_tick
        self._last_tick = now
        self.cycles += 1
        late = dt > LATE_TICK_PERIODS * self.period_s
        if late:
            self.late_cycles += 1
        if self._open_sample is not None and (self._open_sample_late or not self._answered):
            self.missed_cycles += 1
        self._open_sample_late = late
        self._open_sample = None  # until this tick's sample is published
        silent = now - self._last_command
        if silent > self.command_timeout_s and not self._timed_out:
            self._timed_out = True
            if math.isfinite(silent) and not self._standing_reason():
                self._close(f'no valid command for {silent * 1e3:.0f} ms')
        return self.command, dt

    def on_reading(self, l1: float, l2: float) -> bool:
        """The sensor reading of this tick: True if it may be published; a reading that is
        not two finite numbers is not (never a NaN passed on) and closes the valves."""
        if math.isfinite(l1) and math.isfinite(l2):
            return True
        self.sensor_faults += 1
        if not self._standing_reason():
            self._close(f'sensor reading not finite (l1={l1!r}, l2={l2!r})')
        return False

    def sample_published(self, sec: int, nanosec: int) -> None:
        """The sample of this tick went out stamped (sec, nanosec): a command answering it
        must carry that stamp."""
        self._open_sample = (sec, nanosec)
        self._answered = False

    # ---------------------------------------------------------------- latches
    def emergency_stop(self) -> str:
        self.estop_latched = True
        self._close('emergency stop latched (call ~/reset to release)')
        return 'valves closed, emergency stop latched'

    def reset(self) -> tuple[bool, str]:
        """Release a latched emergency stop and a commander conflict (refused while more
        than one publisher is left); the valves stay closed until the next valid command."""
        conflict = self.commanders.conflict is not None
        if not self.estop_latched and not conflict:
            return False, 'nothing latched'
        why_not = self.commanders.reset()
        if why_not:
            return False, f'commander conflict still present: {why_not}'
        released = ' and '.join(name for name, latched in (
            ('emergency stop', self.estop_latched), ('commander conflict', conflict)) if latched)
        self.estop_latched = False
        self._conflict_size = 0
        self._close(f'{released} reset: waiting for the next valid command', WARN)
        return True, f'{released} cleared'

    def refresh(self) -> None:
        """Low-rate housekeeping (with diagnostics): re-read the commanders on the graph
        (``command_sources``, the names of a conflict's nodes)."""
        self.commanders.refresh(self._clock.monotonic())
        if self.commanders.conflict is not None:
            self._describe_conflict()  # names learnt since it began

    def close(self) -> None:
        """Shutdown: valves closed."""
        self._close('driver shutting down', WARN)
