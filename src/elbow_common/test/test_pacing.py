"""elbow_common.pacing: the main loop's periodic callbacks, driven by a test clock."""

import pytest

from elbow_common.pacing import CyclePacer


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def pacer_on(clock, period=0.001):
    calls = []
    return CyclePacer(period, lambda: calls.append(clock.t), clock), calls


def test_first_call_one_period_after_construction_then_on_the_grid():
    clock = Clock()
    pacer, calls = pacer_on(clock)
    assert pacer.wait_s() == pytest.approx(0.001)
    assert not pacer.run_if_due()
    clock.t += 0.001
    assert pacer.wait_s() == 0.0 and pacer.run_if_due()
    assert not pacer.run_if_due()  # once per period, not once per look
    clock.t += 0.0013  # late by 0.3 ms: the next one is still due on the grid, 0.7 ms on
    assert pacer.run_if_due()
    assert pacer.wait_s() == pytest.approx(0.0007)
    assert calls == [pytest.approx(100.001), pytest.approx(100.0023)]
    assert pacer.skipped == 0


def test_whole_missed_periods_are_skipped_and_counted_not_made_up():
    clock = Clock()
    pacer, calls = pacer_on(clock)
    clock.t += 0.0055  # due at 1 ms; 2, 3, 4 and 5 ms went by too
    assert pacer.run_if_due()
    assert not pacer.run_if_due()  # one call for the lot, as an rcl timer
    assert pacer.skipped == 4
    assert pacer.wait_s() == pytest.approx(0.0005)  # back on the grid: 6 ms


def test_a_new_period_applies_from_the_next_call():
    clock = Clock()
    pacer, calls = pacer_on(clock, period=0.01)
    pacer.set_period(0.05)
    assert pacer.wait_s() == pytest.approx(0.01)  # the call already due keeps its time
    clock.t += 0.01
    assert pacer.run_if_due()
    assert pacer.wait_s() == pytest.approx(0.05)


@pytest.mark.parametrize('period', [0.0, -1.0, float('nan')])
def test_a_period_that_is_not_positive_is_refused(period):
    with pytest.raises(ValueError, match='> 0'):
        CyclePacer(period, lambda: None, Clock())
    with pytest.raises(ValueError, match='> 0'):
        CyclePacer(1.0, lambda: None, Clock()).set_period(period)


def test_the_callers_clock_reading_is_used_when_given():
    clock = Clock()
    pacer, calls = pacer_on(clock)
    assert pacer.next_due == pytest.approx(100.001)
    assert not pacer.run_if_due(now=100.0009)
    assert pacer.run_if_due(now=100.001) and pacer.next_due == pytest.approx(100.002)


def test_the_loop_wakes_at_each_deadline_and_runs_what_is_due_fastest_first():
    from elbow_common.pacing import TimerSchedule

    clock = Clock()
    log = []
    unit = 1 / 1024  # exact in binary: deadlines that coincide compare equal
    tick = CyclePacer(unit, lambda: log.append('tick'), clock)
    slow = CyclePacer(2.5 * unit, lambda: log.append('slow'), clock)
    schedule = TimerSchedule([slow, tick])  # in any order: the fastest runs first
    wakes = []
    while len(wakes) < 7:
        clock.t = schedule.next_wake()
        wakes.append((clock.t - 100.0) / unit)
        assert schedule.run_due(clock.t) >= 1
    assert wakes == [1, 2, 2.5, 3, 4, 5, 6]
    assert log == ['tick', 'tick', 'slow', 'tick', 'tick', 'tick', 'slow', 'tick']
    assert schedule.run_due(clock.t) == 0  # nothing due twice


def test_no_pacer_no_wake_up():
    from elbow_common.pacing import TimerSchedule

    schedule = TimerSchedule([])
    assert schedule.next_wake() == float('inf')
    assert schedule.run_due(100.0) == 0


def cycle_schedule(clock, *slower):
    from elbow_common.pacing import TimerSchedule
    unit = 1 / 1024  # exact in binary: deadlines that coincide compare equal
    ticks = []
    tick = CyclePacer(unit, lambda: ticks.append(clock.t), clock)
    return TimerSchedule([tick, *slower], cycle=tick), tick, unit, ticks


def test_deferred_work_runs_in_the_idle_half_of_a_cycle_one_job_per_cycle():
    clock = Clock()
    schedule, tick, unit, ticks = cycle_schedule(clock)
    done = []
    for name in ('refresh', 'report'):
        schedule.defer(lambda name=name: done.append((name, clock.t)))
    assert done == [] and schedule.deferred == 2  # nothing at once: there is a cycle to keep
    wakes = []
    while len(ticks) < 3:
        clock.t = schedule.next_wake()
        wakes.append((clock.t - 100.0) / unit)
        schedule.run_due(clock.t)
    # the first idle half is the one before the first tick; then one job per cycle, half a
    # cycle after each tick; with no job left, the loop wakes for the ticks only
    assert wakes == [0.5, 1, 1.5, 2, 3]
    assert done == [('refresh', 100.0 + 0.5 * unit), ('report', 100.0 + 1.5 * unit)]
    assert schedule.deferred == 0


def test_a_late_wake_loses_the_idle_half_and_never_spins_on_a_past_deadline():
    clock = Clock()
    schedule, tick, unit, ticks = cycle_schedule(clock)
    done = []
    schedule.defer(lambda: done.append(clock.t))
    clock.t = 100.0 + 0.9 * unit  # woke too late in this idle half: too little room
    assert schedule.run_due(clock.t) == 0 and done == []
    assert schedule.next_wake() == pytest.approx(100.0 + unit)  # the tick, not the lost half
    clock.t = schedule.next_wake()
    assert schedule.run_due(clock.t) == 1 and len(ticks) == 1
    assert schedule.next_wake() == pytest.approx(100.0 + 1.5 * unit)  # the next idle half
    clock.t = schedule.next_wake()
    assert schedule.run_due(clock.t) == 1 and done == [pytest.approx(100.0 + 1.5 * unit)]


def test_an_overloaded_loop_still_runs_deferred_work_after_a_bound_of_cycles():
    clock = Clock()
    schedule, tick, unit, ticks = cycle_schedule(clock)
    done = []
    schedule.defer(lambda: done.append(len(ticks)))
    while not done and len(ticks) < 100:
        clock.t = schedule.next_wake()
        if clock.t != tick.next_due:  # every idle half found too late: the chain ran into it
            clock.t = tick.next_due - 0.1 * unit
        schedule.run_due(clock.t)
    assert done == [schedule.MAX_SLOTS_LOST - 1]  # the 20th idle half, not never


def test_deferred_work_waits_behind_the_slower_pacers_of_the_same_idle_half():
    clock = Clock()
    log = []
    slow = CyclePacer(2 / 1024, lambda: log.append(('slow', clock.t)), clock)
    schedule, tick, unit, ticks = cycle_schedule(clock, slow)  # slow moved to 2.5 units
    while len(ticks) < 2:
        clock.t = schedule.next_wake()
        schedule.run_due(clock.t)
    assert clock.t == 100.0 + 2 * unit and log == []
    schedule.defer(lambda: log.append(('job', clock.t)))
    clock.t = schedule.next_wake()
    assert clock.t == 100.0 + 2.5 * unit
    assert schedule.run_due(clock.t) == 2
    assert [name for name, _ in log] == ['slow', 'job']  # the timer first, on its time


def test_without_a_cycle_deferred_work_runs_at_once():
    from elbow_common.pacing import TimerSchedule
    clock = Clock()
    slow = CyclePacer(0.5, lambda: None, clock)
    schedule = TimerSchedule([slow])
    done = []
    schedule.defer(lambda: done.append(clock.t))
    assert done == [100.0] and schedule.deferred == 0
    assert schedule.next_wake() == pytest.approx(100.5)
    with pytest.raises(ValueError, match='one of the pacers'):
        TimerSchedule([slow], cycle=CyclePacer(0.001, lambda: None, clock))
