"""controller_node: the paper's control block (Fig. 4), one PID per piston.

On each measured pose (elbow_angles) it converts reference and measurement to elongations
with the inverse kinematics, forms errorl_i = l_i - l_i* (Eq. 5) and runs one PID per
piston on the tracking error l_i* - l_i, publishing duty cycles in [-1, 1] stamped with the
measurement's stamp, and the controller state. When it is not safe to control (no input
yet, an input stopped, two sources, an emergency stop) it commands f = 0 (valves closed)
and says why: ``elbow_control.supervisor`` decides, this node only wires it to topics.
"""

from __future__ import annotations

from elbow_msgs.msg import ControllerState, DutyCycles, ElbowAngles, Topics
from std_srvs.srv import Trigger

from elbow_common.dds import publishers_on, subscribe_with_source
from elbow_common.diagnostics import Diagnostics, diagnostics_params
from elbow_common.names import BASE_FRAME
from elbow_common.node_main import ElbowNode, run
from elbow_common.params import Param
from elbow_common.qos import STATE_DEPTH, qos_params, stream_qos
from elbow_common.stamps import Decimator, split_ns
from elbow_common.wire import Encoder, MalformedMessage, decode
from elbow_control.controller_state import ControllerStateEncoder
from elbow_control.supervisor import MODE_NAMES, ControllerSupervisor, Cycle, controller_params
from elbow_fk import kinematics


def node_params() -> list[Param]:
    return controller_params() + qos_params() + diagnostics_params() + [
        Param('state_rate_hz', 100.0, 'controller_state is published at this rate (the first '
              'cycle of each 1/rate interval of sample stamps) and at every change of mode [Hz]; '
              '0 = every cycle. At 1 kHz its construction and publication cost more than the '
              'control work itself (docs/performance.md)', (0.0, 10000.0)),
    ]


class ControllerNode(ElbowNode):
    """``clock``: the supervisor's clock (stamps and timeouts; default: the node's ROS
    clock and the OS monotonic clock; tests pass a FakeClock)."""

    node_name = 'controller_node'

    def __init__(self, *, standalone: bool = True, clock=None, **node_options):
        super().__init__(self.node_name, node_params(), standalone=standalone, **node_options)
        if clock is not None:
            self.clock = clock
        p = self.params
        geometry = kinematics.Geometry.from_yaml(p['geometry_file'] or None)
        kinematics.check_workspace(geometry)
        self.supervisor = ControllerSupervisor(
            p, geometry, self.clock, lambda topic: publishers_on(self, topic),
            Topics.MEASURED_ANGLES, Topics.REFERENCE_ANGLES)
        p.on_change(self._parameter_changed)
        self._encoder = Encoder(BASE_FRAME)
        self._state_encoder = ControllerStateEncoder(BASE_FRAME)
        self._state_due = Decimator(p['state_rate_hz'])
        self.received = {'measurements': 0, 'references': 0}  # samples, valid or not

        qos = stream_qos(p['qos_reliability'])
        self._duty_pub = self.create_publisher(DutyCycles, Topics.DUTY_CYCLES, qos)
        self._state_pub = self.create_publisher(ControllerState, Topics.CONTROLLER_STATE, STATE_DEPTH)
        subscribe_with_source(self, ElbowAngles, Topics.MEASURED_ANGLES, self._on_measurement, qos,
                              raw=True)
        subscribe_with_source(self, ElbowAngles, Topics.REFERENCE_ANGLES, self._on_reference,
                              STATE_DEPTH, raw=True)
        self.create_service(Trigger, '~/emergency_stop', self._on_estop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._watchdog_timer = self.create_timer(self.watchdog_period_s, self._watchdog)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        sup = self.supervisor
        self.diagnostics.values.update(
            mode=lambda: MODE_NAMES[sup.mode], resuming=lambda: sup.resume.joining,
            received=self.received,
            reference_held_outside_limits=lambda: sup.extrapolator.held_outside_limits)
        self.diagnostics.on_report.append(self._refresh)
        self._report()

    @property
    def watchdog_period_s(self) -> float:
        """The watchdog's period: a fifth of measurement_timeout_s (followed at run time)."""
        return self.params['measurement_timeout_s'] / 5.0

    def _parameter_changed(self, name, old, new):
        self.supervisor.parameters_changed([name])
        if name == 'measurement_timeout_s':  # a tightened timeout is checked as often
            self._watchdog_timer.timer_period_ns = round(self.watchdog_period_s * 1e9)
        elif name == 'state_rate_hz':
            self._state_due.set_rate(new)

    # ---------------------------------------------------------------- inputs
    def _on_reference(self, data: bytes, source: bytes, sequence: int | None):
        self.received['references'] += 1
        try:
            msg = decode(data)
        except MalformedMessage as exc:
            return self._reject('malformed', str(exc))
        reason = self.supervisor.on_reference(source, msg.sec, msg.nanosec, msg.first, msg.second,
                                              sequence)
        if reason:
            self._reject(reason, f'reference theta={msg.first!r} phi={msg.second!r} rad')

    def _on_measurement(self, data: bytes, source: bytes, sequence: int | None):
        self.received['measurements'] += 1
        try:
            msg = decode(data)
        except MalformedMessage as exc:
            return self._reject('malformed', str(exc))
        result = self.supervisor.on_measurement(source, msg.sec, msg.nanosec, msg.first, msg.second,
                                                sequence)
        if isinstance(result, str):
            return self._reject(result, f'measured theta={msg.first!r} phi={msg.second!r} rad')
        self._publish(result)
        self.diagnostics.end_of_cycle()

    def _reject(self, reason: str, detail: str):
        self.diagnostics.reject(reason, detail)
        self._watchdog()  # a second source or a latch closes the valves now, not at the next tick

    # ---------------------------------------------------------------- outputs
    def _publish(self, cycle: Cycle | None):
        if cycle is None:
            return self._report()
        f1, f2 = cycle.duty
        self._duty_pub.publish(self._encoder.encode(cycle.sec, cycle.nanosec, f1, f2))
        if self._state_due.due(cycle.sec, cycle.nanosec) or cycle.mode_changed:
            self._state_pub.publish(self._state_encoder.encode(cycle))
        self._report()

    def _report(self):
        level, message = self.supervisor.status
        if (level, message) != (self.diagnostics.level, self.diagnostics.message):
            self.diagnostics.set(level, message)

    # ---------------------------------------------------------------- time
    def _watchdog(self):
        self._publish(self.supervisor.watchdog())

    def _refresh(self):
        self.supervisor.refresh()
        self._watchdog()

    # ---------------------------------------------------------------- services
    def _on_estop(self, request, response):
        self._publish(self.supervisor.emergency_stop())
        response.success, response.message = True, 'emergency stop latched: valves closed until ~/reset'
        return response

    def _on_reset(self, request, response):
        response.success, response.message = self.supervisor.reset()
        self._watchdog()  # the WAITING cycle of a release, published at once
        return response

    def close(self):
        """Last words: valves closed (if this never arrives, the plant's command timeout
        closes them)."""
        sec, nanosec = split_ns(round(self.clock.stamp_now() * 1e9))
        self._duty_pub.publish(self._encoder.encode(sec, nanosec, 0.0, 0.0))


def main(argv=None):
    raise SystemExit(run(ControllerNode, argv))


if __name__ == '__main__':
    main()
