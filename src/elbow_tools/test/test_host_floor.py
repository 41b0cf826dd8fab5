"""The host floor's arithmetic (elbow_tools.host_floor): on a clock the test drives, a
sleep that overruns by a known stall must give the rate, late ticks and skipped periods the
plant's counters would give for the same stall. The real machine's figures are the
benchmark's printout, never asserted."""

import pytest

from elbow_tools import host_floor

PERIOD = 1e-3


class StallingClock:
    """monotonic() and sleep(): each sleep ends on time, except those listed, which end
    ``stall_s`` later (the host waking the CPU late)."""

    def __init__(self, stalls: dict[int, float]):
        self.now = 100.0
        self.sleeps = 0
        self.stalls = stalls

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds + self.stalls.get(self.sleeps, 0.0)
        self.sleeps += 1


def test_a_host_that_wakes_on_time_gives_the_full_rate_and_no_late_tick():
    clock = StallingClock({})
    result = host_floor.run_floor(2.0, PERIOD, clock.monotonic, clock.sleep)
    assert result['ticks'] == 2000
    assert result['rate_hz'] == pytest.approx(1000.0)
    assert result['late_ticks'] == 0 and result['skipped_periods'] == 0
    assert sum(result['late_ticks_by_periods'].values()) == 0


def test_a_slow_first_wake_up_falls_in_the_warm_up_not_in_the_counted_window():
    # the first sleep after a change of scheduling took 55 ms on this VM (SCHED_FIFO)
    cold = StallingClock({0: 0.055})
    slow_start = host_floor.run_floor(1.0, PERIOD, cold.monotonic, cold.sleep)
    # counted, the start alone reads as 55 periods lost, and as no late tick (none before it)
    assert slow_start['skipped_periods'] == 55 and slow_start['late_ticks'] == 0
    clock = StallingClock({0: 0.055})
    warmed = host_floor.run_floor(1.0, PERIOD, clock.monotonic, clock.sleep,
                                  warmup_s=host_floor.WARMUP_S)
    assert warmed['skipped_periods'] == 0 and warmed['ticks'] == 1000
    assert warmed['rate_hz'] == pytest.approx(1000.0)


def test_a_stall_of_four_and_a_half_periods_skips_four_and_makes_one_late_tick():
    # the 101st sleep ends 3.5 periods late: its tick comes 4.5 periods after the previous
    # one, which the plant's rule calls late, and the pacer skips the 3 whole periods missed
    clock = StallingClock({100: 3.5 * PERIOD})
    result = host_floor.run_floor(1.0, PERIOD, clock.monotonic, clock.sleep)
    assert result['skipped_periods'] == 3
    assert result['ticks'] == 1000 - 3
    assert result['rate_hz'] == pytest.approx(997.0)
    assert result['late_ticks'] == 1
    assert result['late_tick_mean_periods'] == pytest.approx(4.5)
    assert result['late_ticks_by_periods']['4-5'] == 1


def test_a_tick_under_one_and_a_half_periods_late_is_not_late_and_skips_nothing():
    clock = StallingClock({10: 0.4 * PERIOD, 20: 0.6 * PERIOD})
    result = host_floor.run_floor(0.1, PERIOD, clock.monotonic, clock.sleep)
    # 0.4 periods: the tick 1.4 after the previous, the next on the grid (0.6 after it)
    # 0.6 periods: 1.6 after the previous, late by the plant's rule, still no whole period lost
    assert result['skipped_periods'] == 0 and result['ticks'] == 100
    assert result['late_ticks'] == 1
    assert result['late_ticks_by_periods']['1-2'] == 1


def test_steal_is_the_stolen_share_of_each_cpu_between_two_readings():
    before = {'cpu0': 10.0, 'cpu1': 20.0}
    after = {'cpu0': 10.05, 'cpu1': 20.0}
    assert host_floor.steal_percent(before, after, 10.0) == pytest.approx({'cpu0': 0.5, 'cpu1': 0.0})


def test_steal_seconds_reads_every_cpu_this_process_may_run_on():
    import os
    steal = host_floor.steal_seconds()
    assert {f'cpu{n}' for n in os.sched_getaffinity(0)} <= set(steal)
    assert all(value >= 0.0 for value in steal.values())


def test_the_command_prints_one_result_line_for_the_benchmark(capsys):
    assert host_floor.main(['--duration', '0.05', '--rate', '1000']) == 0
    out = capsys.readouterr().out
    assert out.startswith(host_floor.RESULT_PREFIX)
    import json
    result = json.loads(out[len(host_floor.RESULT_PREFIX):])
    assert result['period_s'] == pytest.approx(1e-3) and result['scheduling'] == {}
    # every tick of the grid ran or was skipped (a stall at the end may skip past it)
    assert result['ticks'] >= 1 and result['ticks'] + result['skipped_periods'] >= 50


def test_the_floor_loads_no_ros():
    # it stands for the host alone: no rclpy, no DDS participant, no executor thread
    import subprocess
    import sys
    probe = 'import sys, elbow_tools.host_floor; print("rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == 'False'
