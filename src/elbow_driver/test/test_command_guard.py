"""CommandGuard, deterministically: every clause of the driver contract that the
conformance suite checks over DDS (elbow_tools.conformance), here on a FakeClock with a
fake publisher graph, to the exact tick."""

from __future__ import annotations

import math

import pytest

from elbow_common.sources import SourceGuard, short_gid
from elbow_common.status import ERROR, OK, WARN
from elbow_common.wire import MalformedMessage, decode
from elbow_common.hazards import MAX_ROD_SPEED_M_S, travel_mm
from elbow_driver.command_guard import guard_params
from guard_rig import CONTROLLER, LIMITS, MAX_AGE, MAX_LEAD, OTHER, PERIOD, ROGUE, TIMEOUT, Rig

NAN, INF = math.nan, math.inf


# ------------------------------------------------------------------------ start-up
def test_valves_closed_at_start_up_until_the_first_valid_command():
    rig = Rig()
    guard = rig.guard
    assert guard.command == (0.0, 0.0) and not guard.valves_open
    assert guard.status == (WARN, 'valves closed: waiting for the first valid command')
    for _ in range(200):  # 0.2 s of ticks, no command: still closed, still only waiting
        assert rig.tick() == (0.0, 0.0)
    assert guard.status[0] == WARN and guard.valves == 'closed (waiting for the first valid command)'
    assert rig.answer(0.4, -0.3) is None
    assert guard.command == (0.4, -0.3) and guard.valves == 'open'
    assert guard.status == (OK, 'following valid commands')
    assert rig.tick() == (0.4, -0.3)


def test_a_valid_command_is_applied_and_counted():
    rig = Rig()
    rig.tick()
    rig.clock.advance(0.0004)  # it arrives 0.4 ms after its sample
    assert rig.answer(-1.0, 1.0) is None  # the limits themselves are valid
    guard = rig.guard
    assert guard.command == (-1.0, 1.0)
    assert guard.commands == 1 and sum(guard.rejected.values()) == 0
    latency = guard.latency.summary()
    assert latency['samples'] == 1 and latency['median_ms'] == pytest.approx(0.4, abs=1e-6)


# ------------------------------------------------------------------------ refused commands
BAD_COMMANDS = {  # id: (f1, f2, stamp offset [s] or a literal (sec, nanosec), reason)
    'nan': (NAN, 0.3, 0.0, 'non_finite_duty'),
    'nan_second': (0.3, NAN, 0.0, 'non_finite_duty'),
    'inf': (INF, 0.3, 0.0, 'non_finite_duty'),
    'minus_inf': (0.3, -INF, 0.0, 'non_finite_duty'),
    'above_one': (1.5, 0.0, 0.0, 'duty_out_of_range'),
    'just_below_minus_one': (0.0, -1.0000001, 0.0, 'duty_out_of_range'),
    'future_stamp': (0.3, 0.3, MAX_LEAD + 0.001, 'stamp_from_future'),
    'old_stamp': (0.3, 0.3, -(MAX_AGE + 0.001), 'stamp_too_old'),
    'older_than_the_last': (0.3, 0.3, -0.0015, 'out_of_order'),  # the last: 1 ms ago
    'same_stamp_as_the_last': (0.3, 0.3, 'the_last', 'out_of_order'),
    'zero_stamp': (0.3, 0.3, (0, 0), 'unstamped'),
    'negative_sec': (0.3, 0.3, (-5, 0), 'unstamped'),
    'nanosec_1e9': (0.3, 0.3, 'nanosec_1e9', 'invalid_stamp'),
}


@pytest.mark.parametrize('kind', BAD_COMMANDS)
def test_each_bad_command_is_refused_counted_and_closes_the_valves_at_once(kind):
    f1, f2, when, reason = BAD_COMMANDS[kind]
    rig = Rig()
    rig.tick()
    assert rig.answer(0.3, -0.2) is None  # the last accepted command, stamped with the sample
    rig.clock.advance(0.001)  # the bad one comes 1 ms later
    assert rig.guard.valves_open
    if when == 'the_last':
        stamp = rig.last_sample
    elif when == 'nanosec_1e9':
        sec, _ = rig.stamp()
        stamp = (sec, 1_000_000_000)
    elif isinstance(when, tuple):
        stamp = when
    else:
        stamp = rig.stamp(when)
    assert rig.send(f1, f2, stamp=stamp) == reason
    guard = rig.guard
    assert guard.command == (0.0, 0.0)  # at once: not at the next tick, not at the timeout
    assert guard.rejected == {reason: 1}
    assert guard.status == (ERROR, f'valves closed: rejected command ({reason.replace("_", " ")})')
    assert guard.valves == f'closed (rejected command ({reason.replace("_", " ")}))'
    assert rig.tick() == (0.0, 0.0)  # and it stays closed


def test_undecodable_bytes_are_refused_counted_and_close_the_valves():
    rig = Rig()
    rig.open()
    with pytest.raises(MalformedMessage):
        decode(b'\x00\x01\x00\x00not a duty cycle message')  # what the node hands the guard
    assert rig.guard.on_malformed() == 'malformed'
    assert rig.guard.command == (0.0, 0.0) and rig.guard.rejected == {'malformed': 1}
    assert rig.guard.status == (ERROR, 'valves closed: rejected command (malformed)')


def test_the_stamp_limits_are_inclusive_of_what_is_fresh():
    """Just inside the lead and the age: valid (the boundaries above are just outside)."""
    rig = Rig()
    assert rig.send(0.1, 0.1, MAX_LEAD - 0.001) is None
    rig = Rig()
    assert rig.send(0.1, 0.1, -(MAX_AGE - 0.001)) is None


def test_a_refused_command_leaves_no_trace_in_the_stamp_history():
    rig = Rig()
    rig.tick()
    sample = rig.last_sample
    assert rig.send(NAN, 0.2, stamp=sample) == 'non_finite_duty'
    assert rig.send(0.2, 1.5, stamp=sample) == 'duty_out_of_range'
    assert rig.answer(0.2, 0.2) is None  # same stamp as the refused ones: still in order
    assert rig.guard.command == (0.2, 0.2)


def test_a_good_command_after_a_refused_one_reopens_the_valves():
    rig = Rig()
    rig.open()
    assert rig.send(NAN, NAN) == 'non_finite_duty'
    rig.tick()
    assert rig.answer(0.1, 0.1) is None and rig.guard.command == (0.1, 0.1)
    assert rig.guard.status == (OK, 'following valid commands')


# ------------------------------------------------------------------------ command timeout
def test_the_command_timeout_closes_the_valves_and_says_so():
    rig = Rig()
    rig.open(0.5, 0.5)
    rig.clock.advance(TIMEOUT - 0.001)
    assert rig.guard.on_tick()[0] == (0.5, 0.5)  # 49 ms of silence: still following
    rig.clock.advance(0.002)
    assert rig.guard.on_tick()[0] == (0.0, 0.0)  # 51 ms: closed at this tick
    assert rig.guard.status == (ERROR, 'valves closed: no valid command for 51 ms')
    assert rig.guard.valves == 'closed (no valid command for 51 ms)'
    rig.tick(0.2)
    assert rig.guard.status[1] == 'valves closed: no valid command for 51 ms'  # said once
    rig.tick()
    assert rig.answer(0.2, 0.0) is None and rig.guard.command == (0.2, 0.0)  # a command reopens


def test_the_timeout_replaces_the_reason_of_an_earlier_refusal():
    rig = Rig()
    rig.open()
    rig.send(1.5, 0.0)
    rig.tick(TIMEOUT + 0.001)
    assert rig.guard.status == (ERROR, 'valves closed: no valid command for 51 ms')


def test_the_timeout_counts_from_the_last_valid_command_not_the_last_received():
    rig = Rig()
    rig.open()
    for _ in range(30):  # refused commands keep coming: they do not keep the valves alive
        rig.clock.advance(0.002)
        rig.send(NAN, 0.0)
    assert rig.guard.on_tick()[0] == (0.0, 0.0)
    assert 'no valid command for 60 ms' in rig.guard.status[1]


# ------------------------------------------------------------------------ closing commands
def test_a_closing_command_is_never_refused_for_its_order():
    rig = Rig()
    rig.tick()
    rig.answer(0.3, 0.3)
    assert rig.send(0.0, 0.0, -0.005) is None  # older than the last: still applied
    assert rig.send(-0.0, 0.0, -0.005) is None  # and again, with the same stamp
    guard = rig.guard
    assert guard.command == (0.0, 0.0) and sum(guard.rejected.values()) == 0
    assert guard.status == (OK, 'following valid commands')
    assert guard.valves == 'closed (commanded: f = 0)'


def test_a_closing_command_is_still_refused_for_a_bad_stamp():
    rig = Rig()
    assert rig.send(0.0, 0.0, stamp=(0, 0)) == 'unstamped'
    assert rig.send(0.0, 0.0, -(MAX_AGE + 0.01)) == 'stamp_too_old'
    assert rig.send(0.0, 0.0, MAX_LEAD + 0.01) == 'stamp_from_future'


def test_the_watchdog_zero_cannot_make_the_next_real_command_look_out_of_order():
    """The controller answers sample k, its watchdog sends a zero stamped 'now' (after sample
    k+1 was taken), then it answers sample k+1: that answer must be applied."""
    rig = Rig()
    rig.tick()
    assert rig.answer(0.3, 0.3) is None  # answers sample k
    rig.tick()
    sample_k1 = rig.last_sample
    rig.clock.advance(0.0007)
    assert rig.send(0.0, 0.0) is None  # the watchdog's zero, stamped now (> sample k+1)
    assert rig.guard.command == (0.0, 0.0)
    rig.clock.advance(0.0001)
    assert rig.send(0.4, 0.4, stamp=sample_k1) is None  # the answer to k+1, older than the zero
    assert rig.guard.command == (0.4, 0.4) and sum(rig.guard.rejected.values()) == 0


def test_a_real_command_stamped_now_would_make_the_next_answer_out_of_order():
    """The same sequence with a non-zero command in the watchdog's place: out of order.
    This is what the closing-command rule prevents."""
    rig = Rig()
    rig.tick()
    rig.answer(0.3, 0.3)
    rig.tick()
    sample_k1 = rig.last_sample
    rig.clock.advance(0.0007)
    assert rig.send(0.1, 0.1) is None
    assert rig.send(0.4, 0.4, stamp=sample_k1) == 'out_of_order'


# ------------------------------------------------------------------------ single commander
def test_a_second_commander_by_gid_closes_names_both_and_latches_until_reset():
    rig = Rig(graph=[CONTROLLER, ROGUE])  # the rogue took the controller's node name
    rig.open()
    guard = rig.guard
    assert rig.answer(0.3, 0.3, source=ROGUE) == 'second_source'
    assert guard.command == (0.0, 0.0)
    level, message = guard.status
    assert level == ERROR
    assert message.startswith('valves closed: 2 sources publish duty_cycles: ')
    assert short_gid(CONTROLLER.gid) in message and short_gid(ROGUE.gid) in message
    assert 'two nodes of the same name' in message and message.endswith('call ~/reset once only one is left')
    # latched: the genuine commander is refused too, whatever it sends
    rig.tick()
    assert rig.answer(0.3, 0.3) == 'source_conflict'
    assert guard.command == (0.0, 0.0) and guard.rejected == {'second_source': 1, 'source_conflict': 1}
    # the rogue leaves the graph: still latched (a deliberate reset releases it)
    rig.graph.remove(ROGUE)
    guard.refresh()
    assert guard.command_sources == 1
    rig.tick()
    assert rig.answer(0.3, 0.3) == 'source_conflict' and guard.command == (0.0, 0.0)
    assert guard.status[1] == message


def test_reset_is_refused_while_two_publishers_remain_then_the_next_command_moves():
    rig = Rig(graph=[CONTROLLER, OTHER])
    rig.open()
    rig.send(0.2, 0.2, source=OTHER)
    guard = rig.guard
    guard.refresh()
    assert guard.command_sources == 2
    ok, why = guard.reset()
    assert not ok and why.startswith('commander conflict still present: 2 publishers on duty_cycles')
    assert '/elbow_tool' in why and guard.command == (0.0, 0.0)
    rig.tick()
    assert rig.answer() == 'source_conflict'
    rig.graph.remove(OTHER)
    assert guard.reset() == (True, 'commander conflict cleared')
    assert guard.status == (WARN, 'valves closed: commander conflict reset: waiting for the next '
                                  'valid command')
    assert rig.tick() == (0.0, 0.0)  # closed until the next valid command ...
    assert rig.answer(0.25, -0.25) is None and guard.command == (0.25, -0.25)  # ... which moves


def test_the_commander_that_stayed_may_be_the_second_one():
    rig = Rig(graph=[CONTROLLER, OTHER])
    rig.open()
    rig.send(0.2, 0.2, source=OTHER)
    rig.graph.remove(CONTROLLER)
    assert rig.guard.reset()[0]
    rig.tick()
    # the one left is the commander now: the other waits (no latch) while it is on the graph
    assert rig.answer(source=CONTROLLER) == 'previous_source_present'
    assert rig.guard.commanders.conflict is None and not rig.guard.reset()[0]  # nothing latched
    rig.tick()
    assert rig.answer(0.1, 0.1, source=OTHER) is None and rig.guard.command == (0.1, 0.1)


def test_a_restarted_controller_takes_over_without_a_conflict():
    """The commander left the graph (a restart gives it a new GID): the next one takes over.
    A restarted process speaks seconds later; within the live window it would be a conflict
    (a genuine source a graph read missed, test_sources)."""
    rig = Rig()
    rig.open()
    rig.graph[:] = [OTHER]
    rig.clock.advance(2 * SourceGuard.LIVE_WINDOW_S)
    rig.tick()
    assert rig.answer(0.1, 0.2, source=OTHER) is None and rig.guard.command == (0.1, 0.2)


def test_command_sources_is_the_publishers_on_the_graph():
    rig = Rig(graph=[])
    assert rig.guard.command_sources == 0
    rig.graph.append(CONTROLLER)
    rig.guard.refresh()
    assert rig.guard.command_sources == 1
    rig.graph.append(OTHER)
    rig.guard.refresh()
    assert rig.guard.command_sources == 2


def test_the_conflict_message_names_a_third_source_too():
    third = OTHER
    rig = Rig(graph=[CONTROLLER, ROGUE, third])
    rig.open()
    rig.send(0.1, 0.1, source=ROGUE)
    rig.send(0.1, 0.1, source=third)
    assert rig.guard.status[1].startswith('valves closed: 3 sources publish duty_cycles')


# ------------------------------------------------------------------------ standing reasons
def test_nothing_refused_replaces_a_latched_emergency_stop():
    rig = Rig(graph=[CONTROLLER, OTHER])
    rig.open()
    rig.guard.emergency_stop()
    standing = rig.guard.status
    assert standing == (ERROR, 'valves closed: emergency stop latched (call ~/reset to release)')
    rig.send(NAN, 0.0)
    rig.guard.on_malformed()
    rig.send(0.3, 0.3, -1.0)
    rig.tick(TIMEOUT * 3)  # and the timeout
    assert rig.guard.on_reading(NAN, 0.0) is False
    rig.send(0.3, 0.3, source=OTHER)  # a newcomer while the silent commander is on the graph
    assert rig.guard.status == standing and rig.guard.command == (0.0, 0.0)
    rig.send(0.3, 0.3, -1.0)  # the commander again (its stale stamp is refused, but it is heard)
    rig.send(0.3, 0.3, source=OTHER)  # now both are live: a conflict begins, the e-stop's reason stays
    assert rig.guard.status == standing and rig.guard.command == (0.0, 0.0)
    assert rig.guard.rejected == {'non_finite_duty': 1, 'malformed': 1, 'stamp_too_old': 2,
                                  'previous_source_present': 1, 'second_source': 1}


def test_nothing_refused_replaces_a_latched_conflict():
    rig = Rig(graph=[CONTROLLER, OTHER])
    rig.open()
    rig.send(0.3, 0.3, source=OTHER)
    standing = rig.guard.status
    rig.send(NAN, 0.0)
    rig.guard.on_malformed()
    rig.tick(TIMEOUT * 3)
    rig.guard.refresh()
    assert rig.guard.status == standing
    assert rig.guard.rejected == {'second_source': 1, 'source_conflict': 1, 'malformed': 1}


# ------------------------------------------------------------------------ emergency stop
def test_emergency_stop_latches_until_reset_then_waits_for_a_command():
    rig = Rig()
    rig.open()
    guard = rig.guard
    assert guard.emergency_stop() == 'valves closed, emergency stop latched'
    assert guard.command == (0.0, 0.0) and guard.estop_latched
    for _ in range(5):  # valid commands keep coming: ignored
        rig.tick()
        assert rig.answer(0.5, 0.5) is None and guard.command == (0.0, 0.0)
    assert guard.reset() == (True, 'emergency stop cleared')
    assert guard.status == (WARN, 'valves closed: emergency stop reset: waiting for the next valid '
                                  'command')
    assert rig.tick() == (0.0, 0.0)  # the command before the reset is not resumed
    assert rig.answer(0.5, 0.5) is None and guard.command == (0.5, 0.5)


def test_reset_with_nothing_latched_changes_nothing():
    rig = Rig()
    rig.open(0.2, 0.2)
    assert rig.guard.reset() == (False, 'nothing latched')
    assert rig.guard.command == (0.2, 0.2)


def test_reset_releases_an_emergency_stop_and_a_conflict_together():
    rig = Rig(graph=[CONTROLLER, OTHER])
    rig.open()
    rig.guard.emergency_stop()
    rig.send(0.1, 0.1, source=OTHER)
    assert not rig.guard.reset()[0] and rig.guard.estop_latched  # two publishers: both stay
    rig.graph.remove(OTHER)
    assert rig.guard.reset() == (True, 'emergency stop and commander conflict cleared')
    assert not rig.guard.estop_latched and rig.guard.commanders.conflict is None


# ------------------------------------------------------------------------ cycle accounting
def test_answered_on_time_cycles_are_neither_late_nor_missed():
    rig = Rig()
    for _ in range(100):
        rig.tick()
        rig.answer()
    rig.tick()
    assert (rig.guard.cycles, rig.guard.late_cycles, rig.guard.missed_cycles) == (101, 0, 0)


def test_a_late_tick_is_counted_once_late_and_once_missed():
    rig = Rig()
    rig.tick()
    rig.answer()
    rig.tick(1.4 * PERIOD)  # 1.4 periods: not late
    rig.answer()
    assert rig.guard.late_cycles == 0
    rig.tick(2.0 * PERIOD)  # late: the cycle of its sample did not close in time ...
    rig.answer()  # ... even though it is answered
    rig.tick()
    rig.answer()
    rig.tick()
    guard = rig.guard
    assert (guard.cycles, guard.late_cycles, guard.missed_cycles) == (5, 1, 1)


def test_unanswered_samples_are_missed_once_each():
    rig = Rig()
    rig.tick()
    rig.tick()  # the first sample got no answer
    stale = rig.last_sample
    rig.tick()
    rig.send(0.1, 0.1, stamp=stale)  # valid, but answers an older sample
    rig.tick()
    rig.answer(NAN, 0.0)  # an answer that is refused does not close the cycle
    rig.tick()
    rig.answer()
    rig.tick()
    assert (rig.guard.cycles, rig.guard.missed_cycles) == (6, 4)


def test_a_late_unanswered_cycle_is_missed_once():
    rig = Rig()
    rig.tick()
    rig.answer()
    rig.tick(3 * PERIOD)  # late, and no answer follows
    rig.tick()
    assert (rig.guard.late_cycles, rig.guard.missed_cycles) == (1, 1)


def test_the_first_tick_reports_the_nominal_period():
    rig = Rig()
    assert rig.guard.on_tick()[1] == PERIOD
    rig.clock.advance(0.0013)
    assert rig.guard.on_tick()[1] == pytest.approx(0.0013)


def test_late_commands_and_the_latency_window():
    rig = Rig()
    ages_ms = [0.2, 0.4, 0.6, 0.8, 1.5]
    for age in ages_ms:
        rig.tick()
        rig.clock.advance(age * 1e-3)
        assert rig.answer() is None
    summary = rig.guard.latency.summary()
    assert summary['samples'] == 5
    assert summary['median_ms'] == pytest.approx(0.6, abs=1e-6)
    assert summary['max_ms'] == pytest.approx(1.5, abs=1e-6)
    assert rig.guard.commands == 5 and rig.guard.late_commands == 1  # 1.5 ms > one period


# ------------------------------------------------------------------------ run-time limits
def test_set_limits_follows_tightened_limits():
    rig = Rig()
    rig.tick()
    assert rig.send(0.1, 0.1, -0.03) is None  # 30 ms old: fine at 0.1 s
    tight = dict(LIMITS, command_timeout_s=0.01, max_stamp_age_s=0.02, max_stamp_lead_s=0.0)
    rig.guard.set_limits(tight)
    assert rig.send(0.1, 0.1, -0.025) == 'stamp_too_old'
    assert rig.send(0.1, 0.1, 0.001) == 'stamp_from_future'
    assert rig.send(0.1, 0.1) is None
    rig.clock.advance(0.009)
    assert rig.guard.on_tick()[0] == (0.1, 0.1)
    rig.clock.advance(0.002)
    assert rig.guard.on_tick()[0] == (0.0, 0.0)  # 11 ms > the new 10 ms timeout
    assert rig.guard.status[1] == 'valves closed: no valid command for 11 ms'


# ------------------------------------------------------------------------ sensors, shutdown
def test_a_non_finite_reading_is_not_published_and_closes_the_valves():
    rig = Rig()
    rig.open()
    assert rig.guard.on_reading(0.01, 0.02) is True and rig.guard.valves_open
    assert rig.guard.on_reading(0.01, NAN) is False
    assert rig.guard.command == (0.0, 0.0) and rig.guard.sensor_faults == 1
    assert rig.guard.status == (ERROR, 'valves closed: sensor reading not finite (l1=0.01, l2=nan)')
    rig.tick()
    assert rig.answer(0.1, 0.1) is None and rig.guard.valves_open  # not latched


def test_an_unpublished_sample_is_not_accounted():
    rig = Rig()
    rig.tick()
    rig.answer()
    rig.clock.advance(PERIOD)
    rig.guard.on_tick()
    rig.guard.on_reading(NAN, NAN)  # no sample this tick: nothing to answer, nothing missed
    rig.tick()
    rig.answer()
    rig.tick()
    assert (rig.guard.cycles, rig.guard.missed_cycles) == (4, 0)


def test_close_closes_the_valves():
    rig = Rig()
    rig.open()
    rig.guard.close()
    assert rig.guard.command == (0.0, 0.0)
    assert rig.guard.status == (WARN, 'valves closed: driver shutting down')


# ------------------------------------------------------------------------ parameters
def test_guard_parameters_are_tighten_only_safety_limits_with_the_hazard_figure():
    params = {p.name: p for p in guard_params()}
    assert set(params) == {'command_timeout_s', 'max_stamp_age_s', 'max_stamp_lead_s'}
    assert all(p.tighten_only for p in params.values())
    timeout = params['command_timeout_s']
    assert timeout.default == 0.05 and timeout.range == (0.005, 0.1)
    assert timeout.change_problem(0.05, 0.06) is not None and timeout.change_problem(0.05, 0.04) is None
    assert f'{MAX_ROD_SPEED_M_S * 1e3:.0f} mm/s' == '80 mm/s' and '80 mm/s' in timeout.description
    assert f'{travel_mm(0.051):.1f} mm at 0.05 s' in timeout.description
    assert travel_mm(0.05) == pytest.approx(4.0, abs=0.05)
