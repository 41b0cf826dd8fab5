"""Real-time scheduling of a node's process: SCHED_FIFO, CPU affinity, PM QoS wake-up
latency. No ROS import: plain Linux calls, applied by ``elbow_common.node_main``."""

from __future__ import annotations

import os
import sys
import threading
from pathlib import Path
from typing import Iterable

from elbow_common.params import ConfigError, Param

CPU_DMA_LATENCY = Path('/dev/cpu_dma_latency')


def realtime_params() -> list[Param]:
    """The scheduling parameters every elbow node has (config/realtime.yaml sets them)."""
    return [
        Param('realtime_priority', 0, 'SCHED_FIFO priority of every thread of the node (its '
              'callbacks and Fast DDS\'s): 1-98 on a machine that runs the loop on dedicated '
              'cores, 0 = the normal time-sharing scheduler. Needs CAP_SYS_NICE or an rtprio '
              'limit; the node refuses to start without it', (0, 98), read_only=True),
        Param('cpu_dma_latency_us', -1, 'while the node runs, ask Linux (PM QoS, '
              '/dev/cpu_dma_latency) to keep every CPU in idle states that wake within this '
              'many microseconds: 0 = poll, no sleep state (a 1 kHz callback then runs ~4x faster '
              'on a KVM guest: caches stay warm); -1 = no request. System-wide, costs idle '
              'power; needs write access to the device', (-1, 100000), read_only=True),
        Param('cpu_affinity', '', 'CPUs every thread of the node may run on, as taskset -c '
              'takes them (e.g. "1" or "0,2-3"); empty = all. A loop node alone on a core '
              'keeps its caches warm', read_only=True),
    ]


def parse_cpu_list(text: str) -> set[int]:
    """'0,2-3' -> {0, 2, 3}; '' -> set(). ConfigError on anything else."""
    cpus: set[int] = set()
    for part in filter(None, (p.strip() for p in text.split(','))):
        lo, sep, hi = part.partition('-')
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ConfigError(f'cpu_affinity {text!r}: {part!r} is not a CPU number or range') from None
        if first < 0 or last < first:
            raise ConfigError(f'cpu_affinity {text!r}: {part!r} is not a CPU number or range')
        cpus.update(range(first, last + 1))
    return cpus


def check_scheduling(values: dict) -> None:
    """Refuse (ConfigError) scheduling parameters the OS will not grant, before the node
    does anything, so it never starts half-configured."""
    cpus = parse_cpu_list(values['cpu_affinity'])
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise ConfigError(f'cpu_affinity {values["cpu_affinity"]!r}: CPU(s) {sorted(cpus - allowed)} '
                          f'not available (this process may use {sorted(allowed)})')
    if values['realtime_priority']:
        set_realtime_priority(values['realtime_priority'], threads=[threading.get_native_id()])
    if values['cpu_dma_latency_us'] >= 0 and not os.access(CPU_DMA_LATENCY, os.W_OK):
        raise ConfigError(f'cpu_dma_latency_us {values["cpu_dma_latency_us"]}: cannot hold a request '
                          f'on {CPU_DMA_LATENCY}: ' + ('not writable by this user'
                                                      if CPU_DMA_LATENCY.exists() else 'no such device'))


def _threads() -> list[int]:
    return sorted(int(t) for t in os.listdir('/proc/self/task'))


def set_cpu_affinity(text: str) -> None:
    """Restrict every thread of this process to the CPUs of ``text`` (taskset -c syntax;
    empty: leave it). Threads created later inherit it. ConfigError if a CPU is not ours."""
    cpus = parse_cpu_list(text)
    if not cpus:
        return
    allowed = os.sched_getaffinity(0)
    if not cpus <= allowed:
        raise ConfigError(f'cpu_affinity {text!r}: CPU(s) {sorted(cpus - allowed)} not available '
                          f'(this process may use {sorted(allowed)})')
    for tid in _threads():
        try:
            os.sched_setaffinity(tid, cpus)
        except ProcessLookupError:
            pass


def request_cpu_wakeup_latency(microseconds: int):
    """Hold a PM QoS request for CPU wake-up latency <= ``microseconds`` (-1: none). The
    request lasts while the returned file stays open (the kernel's rule), so keep it for
    the node's lifetime. Raises ConfigError if the device is missing or not writable."""
    if microseconds < 0:
        return None
    try:
        handle = open(CPU_DMA_LATENCY, 'wb', buffering=0)
        handle.write(int(microseconds).to_bytes(4, sys.byteorder, signed=True))
    except OSError as exc:
        raise ConfigError(f'cpu_dma_latency_us {microseconds}: cannot hold a request on '
                          f'{CPU_DMA_LATENCY}: {exc.strerror or exc}') from None
    return handle


def set_realtime_priority(priority: int, threads: Iterable[int] | None = None) -> None:
    """Put every thread of this process (or ``threads``) under SCHED_FIFO at ``priority``
    (0: leave the scheduler alone). Threads created later inherit it from their creator
    (Linux), so call this once the node and its executor exist. ConfigError if refused."""
    if priority == 0:
        return
    param = os.sched_param(priority)
    try:
        for tid in (_threads() if threads is None else threads):
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            except ProcessLookupError:  # a thread that ended meanwhile
                pass
    except PermissionError:
        raise ConfigError(f'realtime_priority {priority}: SCHED_FIFO refused by the OS (needs '
                          'CAP_SYS_NICE or an rtprio limit, e.g. in /etc/security/limits.conf)') from None


class Scheduling:
    """The scheduling a process holds while its nodes run (``apply`` then ``release``)."""

    def __init__(self, values: dict):
        self.values = values
        self._wakeup = None

    def apply(self) -> None:
        set_cpu_affinity(self.values['cpu_affinity'])
        set_realtime_priority(self.values['realtime_priority'])
        self._wakeup = request_cpu_wakeup_latency(self.values['cpu_dma_latency_us'])

    def release(self) -> None:
        if self._wakeup is not None:
            self._wakeup.close()
            self._wakeup = None
