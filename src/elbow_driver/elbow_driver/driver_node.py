"""DriverNode: the hardware-driver contract (docs/hardware_driver.md) as a node, around
one seam to the hardware, ``ArmInterface``.

The node owns everything the contract asks of a driver: piston_lengths out at
``sensor_rate_hz``, stamped at the sampling instant, frame ``elbow_base``; duty_cycles in,
judged by ``CommandGuard`` (stamps, timeout, single commander, e-stop latch, cycle
accounting); ``~/emergency_stop`` and ``~/reset``; /diagnostics. The hardware is an
``ArmInterface``: ``read`` the two elongations, ``write`` the two duty cycles, ``close``
(de-energise), ``status`` (extra diagnostics). plant_sim_node is a DriverNode around the
simulated arm; a driver for the real arm is a DriverNode around its I/O board, and nothing
else in the graph changes.
"""

from __future__ import annotations

from typing import Callable, Protocol

from elbow_msgs.msg import DutyCycles, PistonLengths, Topics
from std_srvs.srv import Trigger

from elbow_common.dds import publishers_on, subscribe_with_source
from elbow_common.diagnostics import Diagnostics, diagnostics_params
from elbow_common.names import BASE_FRAME
from elbow_common.node_main import ElbowNode
from elbow_common.params import Param
from elbow_common.qos import qos_params, stream_qos
from elbow_common.stamps import split_ns
from elbow_common.wire import Encoder, MalformedMessage, decode
from elbow_driver.command_guard import CommandGuard, guard_params

#: the longest period handed to ``ArmInterface.read``: a process stalled for longer must
#: not become one huge simulation step (a real arm ignores the period)
MAX_READ_PERIOD_S = 0.05


class ArmInterface(Protocol):
    """The hardware behind a DriverNode (what ros2_control's SystemInterface read/write is)."""

    def read(self, period_s: float) -> tuple[float, float]:
        """The piston elongations (l1, l2) [m] now; ``period_s`` since the last read."""

    def write(self, duty: tuple[float, float]) -> None:
        """Drive the valves with duty cycles (f1, f2) in [-1, 1]; (0, 0) closes them."""

    def close(self) -> None:
        """De-energise the valves (shutdown)."""

    def status(self) -> dict:
        """Extra diagnostics key/values (e.g. at_end_stop); read at the diagnostics rate."""


def driver_params() -> list[Param]:
    return guard_params() + qos_params() + [
        Param('sensor_rate_hz', 1000.0, 'rate of the piston-length samples [Hz]', (10.0, 5000.0),
              read_only=True),
    ] + diagnostics_params()


class DriverNode(ElbowNode):
    """See the module docstring. ``make_arm(params)`` builds the hardware from the node's
    parameter values (``driver_params() + params``)."""

    def __init__(self, name: str, params: list[Param], make_arm: Callable[[dict], ArmInterface],
                 *, standalone: bool = True, **node_options):
        super().__init__(name, driver_params() + params, standalone=standalone, **node_options)
        p = self.params
        self.arm = make_arm(p)
        self._written = (0.0, 0.0)
        self.arm.write(self._written)  # closed from the start, whatever the board powered up in
        period = 1.0 / p['sensor_rate_hz']
        self.guard = CommandGuard(period, p, self.clock,
                                  lambda: publishers_on(self, Topics.DUTY_CYCLES))
        self._encoder = Encoder(BASE_FRAME)
        qos = stream_qos(p['qos_reliability'])
        self._pub = self.create_publisher(PistonLengths, Topics.PISTON_LENGTHS, qos)
        subscribe_with_source(self, DutyCycles, Topics.DUTY_CYCLES, self._on_command, qos, raw=True)
        self.create_service(Trigger, '~/emergency_stop', self._on_estop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.params.on_change(lambda *_: self.guard.set_limits(self.params))
        self.create_timer(period, self._tick, cycle=True)  # the loop's clock: nodes' reports wait for its idle time
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        guard = self.guard
        self.diagnostics.rejected = guard.rejected  # the guard counts, diagnostics reports
        self.diagnostics.values.update(
            valves=lambda: guard.valves,
            latency=guard.latency.summary, cycles=lambda: guard.cycles,
            late_cycles=lambda: guard.late_cycles, missed_cycles=lambda: guard.missed_cycles,
            commands=lambda: guard.commands, late_commands=lambda: guard.late_commands,
            command_sources=lambda: guard.command_sources,
            sensor_faults=lambda: guard.sensor_faults)
        self.diagnostics.values.update(self.arm.status())  # in the first report too
        self.diagnostics.on_report.append(self._before_report)
        self._apply()

    # ---------------------------------------------------------------- guard -> valves, status
    def _apply(self) -> None:
        """The guard's duty to the valves (only when it changed) and its status to
        /diagnostics (published at once when it changed)."""
        command = self.guard.command
        if command != self._written:
            self.arm.write(command)
            self._written = command
        level, message = self.guard.status
        if level != self.diagnostics.level or message != self.diagnostics.message:
            self.diagnostics.set(level, message)

    def _before_report(self) -> None:
        self.guard.refresh()
        self._apply()
        self.diagnostics.values.update(self.arm.status())

    def _on_command(self, data: bytes, source: bytes, sequence: int | None) -> None:
        try:
            msg = decode(data)
        except MalformedMessage as exc:
            msg, reason, detail = None, self.guard.on_malformed(), str(exc)
        else:
            reason = self.guard.on_command(source, msg.sec, msg.nanosec, msg.first, msg.second,
                                           sequence)
        self._apply()
        if reason:
            if msg is not None:  # formatted only when refused: two float reprs, 1 kHz otherwise
                detail = f'f1={msg.first!r} f2={msg.second!r} stamp {msg.sec}.{msg.nanosec:09d}'
            self.get_logger().warning(f'refused duty_cycles ({reason}): {detail}',
                                      throttle_duration_sec=1.0)
        self.diagnostics.end_of_cycle()  # the command closes the cycle: idle until the next tick

    def _tick(self) -> None:
        _, dt = self.guard.on_tick()
        # read, then write (ros2_control's order): the interval just ended ran under the valves
        # as they were (a simulator integrates it so: open until this tick closes them on a
        # timeout, as a real valve is); the guard's decision drives them from now on
        l1, l2 = self.arm.read(min(dt, MAX_READ_PERIOD_S))
        self._apply()
        sec, nanosec = split_ns(self.clock.stamp_now_ns())
        l1, l2 = float(l1), float(l2)
        if not self.guard.on_reading(l1, l2):
            self._apply()
            return
        self._pub.publish(self._encoder.encode(sec, nanosec, l1, l2))
        self.guard.sample_published(sec, nanosec)
        self.after_sample(sec, nanosec)

    def after_sample(self, sec: int, nanosec: int) -> None:
        """Hook after each published sample (the simulator publishes its true pose here)."""

    # ---------------------------------------------------------------- services
    def _on_estop(self, request, response):
        response.message = self.guard.emergency_stop()
        response.success = True
        self._apply()
        return response

    def _on_reset(self, request, response):
        response.success, response.message = self.guard.reset()
        self._apply()
        return response

    def close(self) -> None:
        """Shutdown: valves closed, then the hardware de-energised (even if closing failed)."""
        self.guard.close()
        try:
            self.arm.write((0.0, 0.0))
            self._written = (0.0, 0.0)
        finally:
            self.arm.close()
