"""The driver side of the hardware-driver contract: which duty cycles reach the valves.
No ROS import; the clock is injected, so tests drive time (elbow_driver/test).

A driver (plant_sim_node, or a driver for the real arm built on ``elbow_driver.DriverNode``)
hands every received command to ``CommandGuard.on_command`` and asks it, at every sensor
tick, what to apply (``on_tick``). The guard closes the valves (f = 0: the rods hold):

* at start-up, until the first valid command;
* on any refused command: not finite, outside [-1, 1], a malformed stamp, stamped in the
  future or too old, older than the last one (a closing command, f = 0, is never refused
  for its order, so the controller's watchdog command cannot make the next real one look
  out of order);
* when no valid command has come for ``command_timeout_s``;
* while a second commander is heard (``SourceGuard``; latched until a reset);
* while an emergency stop is latched, until ``reset``.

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
from elbow_common.sources import Publisher, SourceGuard
from elbow_common.stamps import StampGuard, stamp_params, stamp_seconds
from elbow_common.status import ERROR, OK, WARN

#: The fastest rod speed of the shipped arm at full duty (plant.yaml: 79 mm/s retracting,
#: 60 mm/s extending). A limit on how long a stale or missing command may act is a limit on
#: how far the rods may travel: 79 mm/s x the limit (docs/safety.md, "Safety limits").
MAX_ROD_SPEED_M_S = 0.079


def guard_params() -> list[Param]:
    """The command guard's parameters (every driver declares them)."""
    return [
        Param('command_timeout_s', 0.05, 'with no valid command for this long the valves close '
              f'[s]; safety limit: at full duty the rods travel up to {MAX_ROD_SPEED_M_S * 1e3:.0f} '
              'mm/s x this (4 mm at 0.05 s, 8 mm at the 0.1 s maximum)', (0.005, 0.1),
              tighten_only=True),
    ] + stamp_params('commands')


class CommandGuard:
    """See the module docstring. ``clock`` has ``stamp_now()`` and ``monotonic()``;
    ``publishers()`` lists the publishers of the command topic (for the single-commander
    rule). ``status`` is (level, message) for the driver's diagnostics."""

    def __init__(self, period_s: float, params: dict, clock,
                 publishers: Callable[[], Sequence[Publisher]], stream: str = 'duty_cycles'):
        self.period_s = float(period_s)
        self.command_timeout_s = float(params['command_timeout_s'])
        self._clock = clock
        self.commanders = SourceGuard(
            stream, StampGuard(params['max_stamp_age_s'], params['max_stamp_lead_s']), publishers)
        self.command = (0.0, 0.0)  # what the valves get: closed until a valid command
        self.status = (WARN, 'valves closed: waiting for the first valid command')
        self.closed_reason = 'waiting for the first valid command'
        self.estop_latched = False
        self.rejected: Counter = Counter()
        self.latency = LatencyWindow()
        self.cycles = self.late_cycles = self.missed_cycles = 0
        self.commands = self.late_commands = 0  # valid commands; of them, later than one period
        self._last_command = -math.inf
        self._timed_out = False
        self._last_tick: float | None = None
        self._open_sample: tuple[int, int] | None = None  # (sec, nanosec) of the last sample
        self._open_sample_late = False
        self._answered = False

    def set_limits(self, params: dict) -> None:
        """Follow run-time changes of the guard's parameters (tighten-only, checked by the node)."""
        self.command_timeout_s = float(params['command_timeout_s'])
        self.commanders.set_stamp_limits(params['max_stamp_age_s'], params['max_stamp_lead_s'])

    # ---------------------------------------------------------------- state
    @property
    def valves_open(self) -> bool:
        return self.command != (0.0, 0.0)

    @property
    def command_sources(self) -> int:
        """Commanders heard: 0 before the first, 1, or every source of a latched conflict."""
        conflict = self.commanders.conflict
        return len(conflict.sources) if conflict else int(self.commanders.expected is not None)

    def _close(self, reason: str, level: int = ERROR) -> None:
        self.command = (0.0, 0.0)
        self.closed_reason = reason
        self.status = (level, f'valves closed: {reason}')

    def _standing_reason(self) -> bool:
        """A latched e-stop or commander conflict: nothing replaces its reason."""
        return self.estop_latched or self.commanders.conflict is not None

    # ---------------------------------------------------------------- commands
    def on_command(self, source: bytes, sec: int, nanosec: int, f1: float, f2: float) -> str | None:
        """One received command; None if it is applied (or would be, but for a latch),
        else the reason it was refused (counted in ``rejected``)."""
        now_stamp, now_mono = self._clock.stamp_now(), self._clock.monotonic()
        closing = f1 == 0.0 and f2 == 0.0
        reason = self.commanders.admit(source, sec, nanosec, now_stamp, now_mono,
                                       advance=not closing)
        if reason == 'out_of_order' and closing:
            reason = None
        if reason is None and not (math.isfinite(f1) and math.isfinite(f2)):
            reason = 'non_finite_duty'
        if reason is None and not (abs(f1) <= 1.0 and abs(f2) <= 1.0):
            reason = 'duty_out_of_range'
        if reason:
            self.rejected[reason] += 1
            if reason in ('second_source', 'source_conflict'):
                self._close(self.commanders.describe_conflict() + '; call ~/reset once only one is left')
            elif not self._standing_reason():
                self._close(f'rejected command ({reason.replace("_", " ")})')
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

    def on_malformed(self) -> str:
        """A command that could not even be decoded: refused, valves closed."""
        self.rejected['malformed'] += 1
        if not self._standing_reason():
            self._close('rejected command (malformed)')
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
        late = dt > 1.5 * self.period_s
        if late:
            self.late_cycles += 1
        if self._open_sample is not None and (self._open_sample_late or not self._answered):
            self.missed_cycles += 1
        self._open_sample_late = late
        silent = now - self._last_command
        if silent > self.command_timeout_s and not self._timed_out:
            self._timed_out = True
            if math.isfinite(silent) and not self._standing_reason():
                self._close(f'no valid command for {silent * 1e3:.0f} ms')
            elif math.isfinite(silent):
                self.command = (0.0, 0.0)
        return self.command, dt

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
        """Release a latched emergency stop and a resolved commander conflict; the valves
        stay closed until the next valid command."""
        if not self.estop_latched and self.commanders.conflict is None:
            return False, 'nothing latched'
        why_not = self.commanders.reset()
        if why_not:
            return False, f'commander conflict still present: {why_not}'
        released = 'emergency stop' if self.estop_latched else 'commander conflict'
        self.estop_latched = False
        self._close(f'{released} reset: waiting for the next valid command', WARN)
        return True, f'{released} cleared'

    def refresh(self) -> None:
        """Low-rate housekeeping (with diagnostics): re-read the commanders on the graph."""
        self.commanders.refresh(self._clock.monotonic())
        if self.commanders.conflict is not None:
            self._close(self.commanders.describe_conflict() + '; call ~/reset once only one is left')

    def close(self) -> None:
        """Shutdown: valves closed."""
        self.command = (0.0, 0.0)
