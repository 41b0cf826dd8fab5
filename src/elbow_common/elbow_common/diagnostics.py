"""One node's entry on /diagnostics (diagnostic_msgs/DiagnosticArray): a level and a
message, counters of rejected input by reason, and the node's own figures."""

from __future__ import annotations

import math
import struct
import time
from collections import Counter
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from elbow_common.params import Param
from elbow_common.stamps import split_ns
from elbow_common.wire import CDR_LE
from elbow_common.status import ERROR, OK, WARN  # noqa: F401  (re-exported for nodes)


_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')


def diagnostics_params() -> list[Param]:
    return [Param('diagnostics_period_s', 0.5, 'period of the /diagnostics status [s]', (0.05, 10.0),
                  read_only=True)]


class Diagnostics:
    """Publishes periodically and at once on every change of level or message.

    ``values`` maps a key to a value or a callable giving it (a dict value becomes one key
    per item, so tools need not parse). ``on_report`` callbacks run before each periodic
    report (the node refreshes its slow checks there, at the diagnostics rate).
    """

    # A report costs 0.3-0.5 ms in a 1 kHz node (its values, the message, publish): sent
    # from the timer it delays the next sample past its period (measured: most of the
    # loop's late cycles came at the nodes' 2 Hz report times). While a loop runs, the
    # report waits for the end of the node's cycle, the idle time before the next sample;
    # with no cycle for LOOP_IDLE_S the timer sends it itself.
    LOOP_IDLE_S = 0.05
    # Nodes sharing a process and a thread (the container) share its cycles too: their
    # reports, due at the same instant, sent in one cycle made it 1.2-1.5 ms long and the
    # next sensor tick late by a whole period (measured: the late ticks lined up on the
    # report times). A report at the end of a cycle waits until the process's last one is
    # REPORT_SPACING_S old: at most one report every few cycles.
    REPORT_SPACING_S = 0.003
    _last_cycle_report = -math.inf  # per process: monotonic time of the last one sent
    # In a process whose main loop keeps a cycle (a driver's sensor tick), the node's
    # ``idle_work`` takes the report instead: its slow checks and its message each in the
    # idle half of a cycle of their own (elbow_common.pacing.TimerSchedule.defer).

    def __init__(self, node: Node, period_s: float, hardware_id: str = 'elbow',
                 monotonic: Callable[[], float] = time.monotonic):
        self._node = node
        self._monotonic = monotonic
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.name = node.get_name()
        self.hardware_id = hardware_id
        self.level, self.message = OK, 'starting'
        self.rejected: Counter = Counter()
        self.values: dict[str, Callable[[], object] | object] = {}
        params = getattr(node, 'params', None)  # an ElbowNode's DeclaredParameters
        if params is not None:  # every run-time change, and every refused one, shows here
            self.values.update(
                parameter_changes=lambda: params.changes, last_parameter_change=lambda: params.last_change,
                parameter_refusals=lambda: params.refused,
                last_parameter_refusal=lambda: params.last_refused)
        self.on_report: list[Callable[[], None]] = []
        self._due = False
        self._deferred = False  # a report handed to idle_work and not sent yet
        self._cycle_seen = -math.inf  # monotonic time of the last end_of_cycle()
        node.create_timer(period_s, self.on_period)

    def on_period(self):
        """The report timer's callback: hand the report to the loop's idle time where the
        process has one (``idle_work``); else report now if no loop runs (or the last one
        never found a cycle's end), else at the end of the node's next cycle."""
        idle_work = getattr(self._node, 'idle_work', None)  # an ElbowNode's, in a main loop
        if idle_work is not None:
            if not self._deferred:  # one report waiting at a time, whatever the loop's delays
                self._deferred = True
                for refresh in self.on_report:  # may change the level: set() reports at once
                    idle_work(refresh)
                idle_work(self._send_deferred)
            return
        if self._due or self._monotonic() - self._cycle_seen >= self.LOOP_IDLE_S:
            self._due = False
            self._periodic_report()
        else:
            self._due = True

    def _send_deferred(self):
        self._deferred = False
        self.publish()

    def _periodic_report(self):
        for refresh in self.on_report:  # may change the level: set() then reports at once
            refresh()
        self.publish()

    def end_of_cycle(self):
        """Call at the end of a loop callback, after its output went out: a report that
        fell due during the cycle is sent now (or at a later cycle's end: REPORT_SPACING_S)."""
        now = self._cycle_seen = self._monotonic()
        if self._due and now - Diagnostics._last_cycle_report >= self.REPORT_SPACING_S:
            Diagnostics._last_cycle_report = now
            self._due = False
            self._periodic_report()

    def set(self, level: int, message: str):
        """Set the level and message; a change is logged and reported at once."""
        changed = (level, message) != (self.level, self.message)
        self.level, self.message = level, message
        if changed:
            # one call site per severity: rclpy refuses a call site whose severity changes
            logger = self._node.get_logger()
            if level == OK:
                logger.info(message)
            elif level == WARN:
                logger.warning(message)
            else:
                logger.error(message)
            self.publish()

    def reject(self, reason: str, detail: str):
        """Count a rejected input; log at most once per reason per second."""
        self.rejected[reason] += 1
        self._node.get_logger().warning(f'rejected input ({reason}): {detail}',
                                        throttle_duration_sec=1.0)

    def publish(self):
        values = {f'rejected_{k}': v for k, v in sorted(self.rejected.items())}
        values['rejected_total'] = sum(self.rejected.values())
        for key, value in self.values.items():
            value = value() if callable(value) else value
            if isinstance(value, dict):
                values.update({f'{key}_{k}': v for k, v in value.items()})
            else:
                values[key] = value
        sec, nanosec = split_ns(self._node.get_clock().now().nanoseconds)
        self._pub.publish(encode_report(sec, nanosec, self.level, self.name, self.message,
                                        self.hardware_id,
                                        [(k, _fmt(v)) for k, v in values.items()]))


def encode_report(sec: int, nanosec: int, level: int, name: str, message: str,
                  hardware_id: str, values: list[tuple[str, str]]) -> bytes:
    """A DiagnosticArray of one DiagnosticStatus (no frame_id) as CDR bytes (XCDR1, little
    endian), for ``publish(bytes)``. Built as rclpy message objects, a report of ~25 values
    cost 0.3-0.7 ms in a 1 kHz process (every KeyValue a checked Python object): long
    enough to make the next sensor tick late. A test checks it against rclpy's."""
    out = bytearray(CDR_LE)

    def align(n):
        out.extend(b'\x00' * (-(len(out) - 4) % n))

    def string(text):
        data = text.encode('utf-8')
        align(4)
        out.extend(_U32.pack(len(data) + 1))
        out.extend(data)
        out.append(0)

    out.extend(_STAMP.pack(sec, nanosec))
    string('')                 # header.frame_id
    align(4)
    out.extend(_U32.pack(1))   # one status
    out.append(level)          # octet
    string(name)
    string(message)
    string(hardware_id)
    align(4)
    out.extend(_U32.pack(len(values)))
    for key, value in values:
        string(key)
        string(value)
    return bytes(out)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)
