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
