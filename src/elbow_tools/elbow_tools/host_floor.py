"""The host's floor under the loop's rate: a process that does nothing but wake on the
loop's grid, measured for a few seconds (``elbow bench`` runs it before each graph).

It keeps the plant's sensor tick without the plant: the same ``CyclePacer`` (a late call
skips the whole periods it missed, as an rcl timer), a sleep until each deadline, no ROS, no
work. Whatever rate and late ticks it shows, no node code can beat on this machine in that
minute: they are the wake-ups the kernel and the hypervisor deliver late. A tick is late by
the plant's rule (``LATE_TICK_PERIODS`` after the previous one). It also reads the CPU time
the hypervisor reports as stolen from each CPU meanwhile (``/proc/stat``, steal).

No ROS import: the clock and the sleep are injected, so tests drive time.

    python -m elbow_tools.host_floor [--duration 10] [--rate 1000]
        [--realtime-priority 0] [--cpu-affinity ''] [--cpu-dma-latency-us -1]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Callable

from elbow_common.pacing import CyclePacer
from elbow_driver.command_guard import LATE_TICK_PERIODS

RESULT_PREFIX = 'host floor result: '
#: ticks on the grid before the counted window [s], as the benchmark lets a graph run before
#: it counts: under SCHED_FIFO with a CPU wake-up latency of 0 the first sleep took 55 ms
#: (measured), which counted as 53 periods lost made the real-time floor read 995 Hz
WARMUP_S = 0.2
# late ticks are binned by how late they came, in periods (the last bin: that many or more)
LATENESS_BINS = (1, 2, 3, 4, 5, 8)


def steal_seconds() -> dict[str, float]:
    """CPU time stolen by the hypervisor from each CPU since boot [s] ({} off Linux)."""
    ticks = os.sysconf('SC_CLK_TCK')
    out = {}
    try:
        with open('/proc/stat') as f:
            for line in f:
                fields = line.split()
                if fields[0].startswith('cpu') and fields[0] != 'cpu' and len(fields) > 8:
                    out[fields[0]] = int(fields[8]) / ticks
    except OSError:
        pass
    return out


def steal_percent(before: dict[str, float], after: dict[str, float], wall_s: float) -> dict[str, float]:
    """Stolen CPU time between two ``steal_seconds`` readings, in % of each CPU."""
    return {cpu: 100.0 * (after[cpu] - before[cpu]) / wall_s for cpu in before if cpu in after}


def run_floor(duration_s: float, period_s: float,
              monotonic: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep, warmup_s: float = 0.0) -> dict:
    """Tick on a ``period_s`` grid for ``duration_s``, doing nothing; the figures the plant's
    own counters would give (rate, late ticks, skipped periods) with no loop behind them.
    The grid's first ``warmup_s`` are ticked and not counted."""
    if warmup_s > 0.0:
        run_floor(warmup_s, period_s, monotonic, sleep)
    ticks = late = 0
    lateness_periods: list[float] = []  # interval / period of each late tick
    last = None

    def tick():
        nonlocal ticks, late, last
        now = monotonic()
        if last is not None and now - last > LATE_TICK_PERIODS * period_s:
            late += 1
            lateness_periods.append((now - last) / period_s)
        last = now
        ticks += 1

    pacer = CyclePacer(period_s, tick, monotonic)
    # the grid's ticks due in the window; half a period of slack for the sum's rounding
    end = pacer.next_due - period_s + duration_s + period_s / 2
    while pacer.next_due <= end:
        wait = pacer.wait_s()
        if wait > 0.0:
            sleep(wait)
        pacer.run_if_due()  # False after a sleep that ended early: wait again
    bins = {}
    for i, low in enumerate(LATENESS_BINS):
        high = LATENESS_BINS[i + 1] if i + 1 < len(LATENESS_BINS) else float('inf')
        label = f'{low}-{high}' if high != float('inf') else f'{low}+'
        bins[label] = sum(1 for x in lateness_periods if low <= x < high)
    return {'duration_s': duration_s, 'period_s': period_s, 'ticks': ticks,
            'rate_hz': ticks / duration_s, 'late_ticks': late, 'late_tick_fraction': late / max(1, ticks),
            'skipped_periods': pacer.skipped,
            'late_tick_mean_periods': (sum(lateness_periods) / late) if late else 0.0,
            'late_tick_max_periods': max(lateness_periods, default=0.0),
            'late_ticks_by_periods': bins}


def measure(duration_s: float, period_s: float, scheduling: dict | None = None) -> dict:
    """``run_floor`` on this machine's clock, with ``scheduling`` (realtime_priority,
    cpu_affinity, cpu_dma_latency_us, as ``elbow_common.realtime.Scheduling`` takes them)
    held meanwhile, and the steal over the same window."""
    from elbow_common.realtime import Scheduling
    held = Scheduling(scheduling) if scheduling else None
    if held is not None:
        held.apply()
    try:
        before, t0 = steal_seconds(), time.monotonic()
        result = run_floor(duration_s, period_s, warmup_s=WARMUP_S)
        result['steal_percent'] = steal_percent(before, steal_seconds(), time.monotonic() - t0)
    finally:
        if held is not None:
            held.release()
    result['scheduling'] = scheduling or {}
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='python -m elbow_tools.host_floor',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=10.0, metavar='S', help='seconds (default 10)')
    ap.add_argument('--rate', type=float, default=1000.0, metavar='HZ', help='tick rate (default 1000)')
    ap.add_argument('--realtime-priority', type=int, default=0, help='SCHED_FIFO priority (0: none)')
    ap.add_argument('--cpu-affinity', default='', help='CPUs, as taskset -c takes them (empty: all)')
    ap.add_argument('--cpu-dma-latency-us', type=int, default=-1,
                    help='PM QoS CPU wake-up latency request while it runs (-1: none)')
    args = ap.parse_args(argv)
    if not (args.duration > 0 and args.rate > 0):
        ap.error('--duration and --rate must be > 0')
    scheduling = {'realtime_priority': args.realtime_priority, 'cpu_affinity': args.cpu_affinity,
                  'cpu_dma_latency_us': args.cpu_dma_latency_us}
    if scheduling == {'realtime_priority': 0, 'cpu_affinity': '', 'cpu_dma_latency_us': -1}:
        scheduling = None  # the time-sharing scheduler, as the default deployment runs
    print(RESULT_PREFIX + json.dumps(measure(args.duration, 1.0 / args.rate, scheduling)), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
