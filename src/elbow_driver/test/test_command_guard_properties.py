"""CommandGuard under hypothesis: random sequences of commands (any source, stamp, duty),
malformed messages, ticks, clock steps, graph changes, e-stops, resets and tightened
limits, checked step by step against a plain model of the contract.

The property: the valves are open only if the last command-related event was a valid
command (finite, in [-1, 1], not both zero, a well-formed stamp within the age and lead
limits, newer than the last non-closing command of its source), from the expected source
(the single-commander rule), with no tick more than the timeout after it, and no
emergency stop or commander conflict latched; and then they carry exactly that command.
It also checks the counts (refused by reason, cycles, late and missed cycles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from elbow_common.stamps import NS_PER_S, stamp_seconds
from elbow_common.sources import SourceGuard
from guard_rig import CONTROLLER, LIMITS, OTHER, PERIOD, ROGUE, Rig

LIVE_WINDOW_S = SourceGuard.LIVE_WINDOW_S  # the guard uses the default live window

SOURCES = (CONTROLLER, ROGUE, OTHER)
DUTIES = [(0.3, -0.2), (-1.0, 1.0), (0.0, 0.5), (0.0, 0.0), (-0.0, 0.0), (math.nan, 0.1),
          (0.1, math.inf), (-math.inf, 0.0), (1.5, 0.0), (0.0, -1.0000001)]
# stamp offsets from now [s], away from the limits (the boundaries are the unit tests')
OFFSETS = [0.0, -0.0004, -0.0011, -0.002, -0.03, -0.0995, -0.1005, -0.5, 0.004, 0.0105, 0.02]
STAMPS = st.one_of(st.sampled_from(OFFSETS), st.sampled_from(['sample', 'zero', 'bad_nanosec']))
TIGHTER = [dict(LIMITS), dict(LIMITS, command_timeout_s=0.02), dict(LIMITS, max_stamp_age_s=0.02),
           dict(LIMITS, max_stamp_lead_s=0.0), dict(LIMITS, command_timeout_s=0.006,
                                                     max_stamp_age_s=0.005, max_stamp_lead_s=0.001)]

command = st.tuples(st.just('command'), st.sampled_from(range(len(SOURCES))), STAMPS,
                    st.sampled_from(DUTIES))
answer = st.tuples(st.just('answer'), st.sampled_from(DUTIES[:4]))  # the controller's normal reply
tick = st.tuples(st.just('tick'), st.sampled_from([PERIOD, PERIOD, PERIOD, 0.0014, 0.0016, 0.003,
                                                   0.0195, 0.0205, 0.0495, 0.0505, 0.2]))
rare = st.one_of(
    st.tuples(st.just('advance'), st.sampled_from([0.0, 0.0003, 0.001, 0.01, 0.06])),
    st.tuples(st.just('malformed')),
    st.tuples(st.just('estop')),
    st.tuples(st.just('reset')),
    st.tuples(st.just('refresh')),
    st.tuples(st.just('join'), st.sampled_from(range(len(SOURCES)))),
    st.tuples(st.just('leave'), st.sampled_from(range(len(SOURCES)))),
    st.tuples(st.just('tighten'), st.sampled_from(range(len(TIGHTER)))),
)
# mostly the loop (tick, answer), with the rest mixed in
operation = st.one_of(tick, tick, tick, answer, answer, answer, command, command, rare)


@dataclass
class Model:
    """The contract, written out plainly (mirrors the rules, not the guard's code)."""

    limits: dict
    graph: list
    expected: bytes | None = None
    expected_heard: float = -math.inf  # monotonic time the expected source was last heard
    conflict: bool = False
    last_stamp: float = -math.inf  # newest non-closing command of the expected source
    estop: bool = False
    open_command: tuple | None = None  # (f1, f2) the valves carry, None = closed
    last_valid_arrival: float = -math.inf
    rejected: dict = field(default_factory=dict)
    cycles: int = 0
    late: int = 0
    missed: int = 0
    last_tick: float | None = None
    sample: tuple | None = None
    sample_late: bool = False
    answered: bool = False

    def refuse(self, reason):
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.open_command = None

    def stamp_reason(self, sec, nanosec, now_stamp):
        if not 0 <= nanosec < NS_PER_S:
            return 'invalid_stamp'
        if sec <= 0:
            return 'unstamped'
        stamp = stamp_seconds(sec, nanosec)
        if stamp > now_stamp + self.limits['max_stamp_lead_s']:
            return 'stamp_from_future'
        if stamp < now_stamp - self.limits['max_stamp_age_s']:
            return 'stamp_too_old'
        if stamp <= self.last_stamp:
            return 'out_of_order'
        return None

    def command(self, gid, sec, nanosec, f1, f2, now_stamp, now_mono):
        gids = [p.gid for p in self.graph]
        if self.conflict:
            return self.refuse('source_conflict')
        if gid != self.expected:
            if self.expected is not None:
                if now_mono - self.expected_heard <= LIVE_WINDOW_S:  # both speaking, whatever
                    self.conflict = True                         # the graph lists this instant
                    return self.refuse('second_source')
                if self.expected in gids:
                    return self.refuse('previous_source_present')  # a newcomer waits
            self.expected, self.last_stamp = gid, -math.inf
        self.expected_heard = now_mono
        closing = f1 == 0.0 and f2 == 0.0
        reason = self.stamp_reason(sec, nanosec, now_stamp)
        if reason == 'out_of_order' and closing:
            reason = None
        if reason is None and not (math.isfinite(f1) and math.isfinite(f2)):
            reason = 'non_finite_duty'
        elif reason is None and not (abs(f1) <= 1.0 and abs(f2) <= 1.0):
            reason = 'duty_out_of_range'
        if reason:
            return self.refuse(reason)
        if not closing:
            self.last_stamp = stamp_seconds(sec, nanosec)
        self.last_valid_arrival = now_mono
        if (sec, nanosec) == self.sample:
            self.answered = True
        if not self.estop:
            self.open_command = None if closing else (f1, f2)

    def tick(self, now_mono, period):
        dt = period if self.last_tick is None else now_mono - self.last_tick
        self.last_tick = now_mono
        self.cycles += 1
        late = dt > 1.5 * period
        self.late += late
        if self.sample is not None and (self.sample_late or not self.answered):
            self.missed += 1
        self.sample_late = late
        if now_mono - self.last_valid_arrival > self.limits['command_timeout_s']:
            self.open_command = None

    def reset(self):
        if not (self.estop or self.conflict):
            return False
        if self.conflict:
            if len(self.graph) > 1:
                return False
            self.conflict = False
            self.expected = self.graph[0].gid if self.graph else None
            self.expected_heard = -math.inf
            self.last_stamp = -math.inf
        self.estop = False
        self.open_command = None
        return True

    def refresh(self):
        if not self.conflict and self.expected not in [p.gid for p in self.graph]:
            self.expected, self.last_stamp, self.expected_heard = None, -math.inf, -math.inf


def command_stamp(rig: Rig, kind):
    if kind == 'zero':
        return 0, 0
    if kind == 'bad_nanosec':
        return rig.stamp()[0], NS_PER_S + 7
    if kind == 'sample':
        return rig.last_sample or rig.stamp()
    return rig.stamp(kind)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(operation, min_size=20, max_size=150), st.booleans())
def test_the_valves_are_open_only_for_a_valid_fresh_command_from_the_one_commander(ops, rogue_on):
    rig = Rig(graph=[CONTROLLER, ROGUE] if rogue_on else [CONTROLLER])
    guard, clock = rig.guard, rig.clock
    model = Model(dict(LIMITS), rig.graph)  # the same list: graph changes reach both
    for op in ops:
        kind = op[0]
        if kind in ('command', 'answer'):
            if kind == 'command':
                source, stamp, (f1, f2) = SOURCES[op[1]], command_stamp(rig, op[2]), op[3]
            else:
                source, stamp, (f1, f2) = CONTROLLER, command_stamp(rig, 'sample'), op[1]
            reason = guard.on_command(source.gid, *stamp, f1, f2)
            before = sum(model.rejected.values())
            model.command(source.gid, *stamp, f1, f2, clock.stamp_now(), clock.monotonic())
            assert (reason is not None) == (sum(model.rejected.values()) > before), (op, reason)
        elif kind == 'tick':
            clock.advance(op[1])
            guard.on_tick()
            model.tick(clock.monotonic(), PERIOD)
            rig.last_sample = model.sample = rig.stamp()
            model.answered = False
            guard.sample_published(*rig.last_sample)
        elif kind == 'advance':
            clock.advance(op[1])
        elif kind == 'malformed':
            guard.on_malformed()
            model.refuse('malformed')
        elif kind == 'estop':
            guard.emergency_stop()
            model.estop, model.open_command = True, None
        elif kind == 'reset':
            assert guard.reset()[0] == model.reset()
        elif kind == 'refresh':
            guard.refresh()
            model.refresh()
        elif kind == 'join' and SOURCES[op[1]] not in rig.graph:
            rig.graph.append(SOURCES[op[1]])
        elif kind == 'leave' and SOURCES[op[1]] in rig.graph:
            rig.graph.remove(SOURCES[op[1]])
        elif kind == 'tighten':
            model.limits = dict(TIGHTER[op[1]])
            guard.set_limits(model.limits)

        # the property, after every step
        if guard.valves_open:
            assert not guard.estop_latched and guard.commanders.conflict is None
            assert guard.commanders.expected == model.expected
        assert guard.command == (model.open_command or (0.0, 0.0)), op
        assert guard.estop_latched == model.estop and (guard.commanders.conflict is not None) == model.conflict
        assert dict(guard.rejected) == model.rejected
        assert (guard.cycles, guard.late_cycles, guard.missed_cycles) == (model.cycles, model.late,
                                                                          model.missed)
        assert guard.status[1].startswith('valves closed: ') != (guard.status[1] == 'following valid commands')
