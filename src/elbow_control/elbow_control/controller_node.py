"""controller_node: the paper's control block (Fig. 4), one PID per piston.

On each measured pose (elbow_angles) it converts reference and measurement to
elongations with the inverse kinematics, forms errorl_i = l_i - l_i* (Eq. 5),
and runs one PID per piston on the tracking error l_i* - l_i, publishing duty
cycles in [-1, 1] (stamped with the measurement's stamp) and the controller state.

Whenever it cannot control safely -- no reference yet, measurements or
references stopped, an input rejected, a second reference source, an emergency
stop -- it commands f = 0 (valves closed: the pistons hold) and says why on
/diagnostics and in ControllerState.mode. Every resume starts from a reset PID,
so nothing stored from before the interruption kicks the valves.
"""

from __future__ import annotations

import math
from pathlib import Path

from elbow_msgs.msg import ControllerState, DutyCycles, ElbowAngles, Topics
from rclpy.node import Node
from std_srvs.srv import Trigger

from elbow_control.control_law import ElbowController, ReferenceExtrapolator
from elbow_control.pid import PidGains
from elbow_fk import kinematics
from elbow_fk.parameter_files import load_ros_parameters
from elbow_fk.node_tools import (ERROR, OK, WARN, Diagnostics, Param, ParameterCache, StampGuard,
                                 clock_ns, common_params, declare_parameters, monotonic,
                                 other_publishers, run, stamp_seconds, stream_qos)

MODE_NAMES = {ControllerState.MODE_WAITING: 'waiting', ControllerState.MODE_RUNNING: 'running',
              ControllerState.MODE_TIMEOUT: 'timeout', ControllerState.MODE_ESTOP: 'emergency stop',
              ControllerState.MODE_FAULT: 'fault'}
GAIN_PARAMS = ('kp', 'ki', 'kd', 'derivative_filter_tau_s', 'antiwindup', 'tracking_time_constant_s')
MEASUREMENT_TOLERANCE_RAD = math.radians(2.0)  # measured poses this far outside the joint ranges pass


DEFAULTS_FILE = Path(__file__).resolve().parent / 'data' / 'controller.yaml'


def controller_params() -> list[Param]:
    d = load_ros_parameters(DEFAULTS_FILE, 'controller_node')
    return common_params() + [
        Param('kp', float(d['kp']), 'proportional gain [duty per metre of elongation error]',
              (0.0, 10000.0)),
        Param('ki', float(d['ki']), 'integral gain [duty per metre second]', (0.0, 100000.0)),
        Param('kd', float(d['kd']), 'derivative gain [duty second per metre]', (0.0, 100.0)),
        Param('derivative_filter_tau_s', float(d['derivative_filter_tau_s']),
              'time constant of the derivative filter [s]; 0 = unfiltered', (0.0, 1.0)),
        Param('antiwindup', d['antiwindup'], 'integrator anti-windup scheme',
              choices=('back_calculation', 'conditional_integration', 'none')),
        Param('tracking_time_constant_s', float(d['tracking_time_constant_s']),
              'back-calculation tracking time constant [s]; 0 = sqrt(kd/ki)', (0.0, 10.0)),
        Param('measurement_timeout_s', 0.05, 'with no valid measurement for this long, valves '
              'are closed [s]', (0.002, 5.0)),
        Param('reference_timeout_s', 0.5, 'with no valid reference for this long, valves are '
              'closed [s]', (0.01, 60.0)),
        Param('reference_extrapolation_s', float(d['reference_extrapolation_s']), 'between reference samples the reference '
              'continues along the slope of the last two for at most this long (first-order '
              'hold: a 100 Hz reference then drives the 1 kHz loop without 10 ms steps); '
              '0 = hold each sample [s]', (0.0, 1.0)),
        Param('reference_max_rate_rad_s', float(d['reference_max_rate_rad_s']), 'a reference slope steeper than this on either '
              'axis is a step (step profile, restarted profile): it is held, not continued '
              '[rad/s]', (0.01, 100.0)),
        Param('nominal_period_s', 0.001, 'period assumed for the first cycle after a (re)start [s]',
              (0.0001, 0.1)),
        Param('state_every_n', 1, 'publish controller_state every n-th cycle', (1, 1000)),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one',
              read_only=True),
    ]


class ControllerNode(Node):
    node_name = 'controller_node'

    def __init__(self):
        super().__init__(self.node_name)
        p = declare_parameters(self, controller_params())
        self.geometry = kinematics.Geometry.from_yaml(p['geometry_file'] or None)
        kinematics.check_workspace(self.geometry)
        self.law = ElbowController(self.geometry, self._gains())
        self._stamps = StampGuard(p['max_stamp_age_s'], p['max_stamp_lead_s']).follow(self)
        self._ref_stamps = StampGuard(p['reference_timeout_s'], p['max_stamp_lead_s']).follow(
            self, age_key='reference_timeout_s')
        self.reference: tuple[float, float] | None = None  # last valid sample
        self._extrapolator = ReferenceExtrapolator(
            (self.geometry.theta_limits, self.geometry.phi_limits),
            p['reference_extrapolation_s'], p['reference_max_rate_rad_s'])
        self._last_reference = -math.inf
        self._last_measurement = -math.inf
        self._previous_stamp: float | None = None
        self.mode = ControllerState.MODE_WAITING
        self._latched: int | None = None  # MODE_ESTOP or MODE_FAULT until reset/resolved
        self._cycle = 0
        # hot path: cached parameters, a cheap clock read, plain-float range checks and
        # reused outgoing messages (publish() serialises them at once)
        self._params = ParameterCache(self, p)
        self._now_ns = clock_ns(self)
        (self._th_lo, self._th_hi), (self._ph_lo, self._ph_hi) = (self.geometry.theta_limits,
                                                                  self.geometry.phi_limits)
        self._duty = DutyCycles()
        self._state = ControllerState()

        qos = stream_qos(p['qos_reliability'])
        self._duty_pub = self.create_publisher(DutyCycles, Topics.DUTY_CYCLES, qos)
        self._state_pub = self.create_publisher(ControllerState, Topics.CONTROLLER_STATE, 10)
        self.create_subscription(ElbowAngles, Topics.MEASURED_ANGLES, self._on_measurement, qos)
        self.create_subscription(ElbowAngles, Topics.REFERENCE_ANGLES, self._on_reference, 10)
        self.create_service(Trigger, '~/emergency_stop', self._on_estop)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.create_timer(p['measurement_timeout_s'] / 5.0, self._watchdog)
        # 50 Hz, as the plant's commander check: a second source's references are taken
        # from the moment DDS matches it until this notices (0.1 s let ~50-60 ms through)
        self.create_timer(0.02, self._check_reference_sources)
        self.diagnostics = Diagnostics(self, p['diagnostics_period_s'])
        self.diagnostics.values.update(
            mode=lambda: MODE_NAMES[self.mode],
            reference_held_outside_limits=lambda: self._extrapolator.held_outside_limits)
        self.diagnostics.set(WARN, 'waiting for reference and measurement')

    # -- parameters ---------------------------------------------------------
    def _param(self, name):
        return self.get_parameter(name).value

    def _gains(self) -> PidGains:
        return PidGains(kp=self._param('kp'), ki=self._param('ki'), kd=self._param('kd'),
                        u_min=-1.0, u_max=1.0,
                        derivative_filter_tau=self._param('derivative_filter_tau_s'),
                        antiwindup=self._param('antiwindup'),
                        tracking_time_constant=self._param('tracking_time_constant_s'))

    def _on_parameters_set(self, params):
        for p in params:
            if p.name == 'reference_extrapolation_s':
                self._extrapolator.max_horizon_s = p.value
            elif p.name == 'reference_max_rate_rad_s':
                self._extrapolator.max_rate_rad_s = p.value
        if any(p.name in GAIN_PARAMS for p in params):
            gains = self._gains()
            self.law.set_gains(gains)  # bumpless in ki: the integral is rescaled
            self.get_logger().info(f'gains now kp={gains.kp} ki={gains.ki} kd={gains.kd}')

    # -- inputs -------------------------------------------------------------
    def _now(self) -> float:
        return self._now_ns() * 1e-9

    def _on_reference(self, msg: ElbowAngles):
        stamp = stamp_seconds(msg.header.stamp)
        reason = self._ref_stamps.check(stamp, self._now())
        if reason is None and not (math.isfinite(msg.theta) and math.isfinite(msg.phi)):
            reason = 'non_finite_reference'
        if reason is None and not self.geometry.in_workspace(msg.theta, msg.phi):
            reason = 'reference_out_of_range'
        if reason:
            self.diagnostics.reject(reason, f'reference theta={msg.theta!r} phi={msg.phi!r} rad')
            return
        self.reference = (msg.theta, msg.phi)
        self._extrapolator.add(stamp, msg.theta, msg.phi)
        self._last_reference = monotonic()

    def _on_measurement(self, msg: ElbowAngles):
        stamp = stamp_seconds(msg.header.stamp)
        reason = self._stamps.check(stamp, self._now())
        if reason is None and not (math.isfinite(msg.theta) and math.isfinite(msg.phi)):
            reason = 'non_finite_measurement'
        tol = MEASUREMENT_TOLERANCE_RAD  # Geometry.in_workspace(theta, phi, tol), on two floats
        if reason is None and not (self._th_lo - tol <= msg.theta <= self._th_hi + tol
                                   and self._ph_lo - tol <= msg.phi <= self._ph_hi + tol):
            reason = 'measurement_out_of_range'
        if reason:
            self.diagnostics.reject(reason, f'measured theta={msg.theta!r} phi={msg.phi!r} rad')
            return
        self._last_measurement = monotonic()
        self._control(msg, stamp)

    # -- the control cycle ----------------------------------------------------
    def _control(self, msg: ElbowAngles, stamp: float):
        params = self._params
        reference_fresh = monotonic() - self._last_reference <= params['reference_timeout_s']
        if self._latched is not None:
            return self._hold(self._latched, msg.header, msg)
        if self.reference is None or not reference_fresh:
            mode = ControllerState.MODE_WAITING if self.reference is None else ControllerState.MODE_TIMEOUT
            return self._hold(mode, msg.header, msg)
        if self.mode != ControllerState.MODE_RUNNING:
            self._restart()
            self._set_mode(ControllerState.MODE_RUNNING, OK, 'tracking the reference')
        dt = params['nominal_period_s'] if self._previous_stamp is None else stamp - self._previous_stamp
        self._previous_stamp = stamp
        reference = self._extrapolator.at(stamp)
        out = self.law.update(reference, (msg.theta, msg.phi), dt)
        duty = self._duty
        duty.header = msg.header
        duty.f1, duty.f2 = out.duty
        self._duty_pub.publish(duty)
        self._cycle += 1
        if self._cycle % params['state_every_n'] == 0:
            # every field is written each cycle, the arrays in place (no new numpy arrays)
            state = self._state
            state.header = msg.header
            state.mode = self.mode
            state.reference_theta, state.reference_phi = reference
            state.measured_theta, state.measured_phi = msg.theta, msg.phi
            state.reference_length[:] = out.reference_length
            state.measured_length[:] = out.measured_length
            state.error[:] = out.error
            a, b = out.pid
            p, i, d, u = state.p_term, state.i_term, state.d_term, state.duty
            p[0], p[1], i[0], i[1], d[0], d[1] = a.p, b.p, a.i, b.i, a.d, b.d
            u[0], u[1] = out.duty
            state.saturated = [bool(a.saturated), bool(b.saturated)]
            self._state_pub.publish(state)
        self.diagnostics.end_of_cycle()

    def _restart(self):
        self.law.reset()
        self._previous_stamp = None

    def _hold(self, mode: int, header, measurement: ElbowAngles | None = None):
        """Close both valves, publish why."""
        self._duty_pub.publish(DutyCycles(header=header, f1=0.0, f2=0.0))
        state = ControllerState(header=header, mode=mode)
        if self.reference is not None:
            state.reference_theta, state.reference_phi = self.reference
        if measurement is not None:
            state.measured_theta, state.measured_phi = measurement.theta, measurement.phi
        self._state_pub.publish(state)
        if mode != self.mode:
            self._restart()
            level = WARN if mode == ControllerState.MODE_WAITING else ERROR
            self._set_mode(mode, level, f'valves closed: {MODE_NAMES[mode]}')

    def _set_mode(self, mode: int, level: int, message: str):
        self.mode = mode
        self.diagnostics.set(level, message)

    def _watchdog(self):
        now = monotonic()
        silent_for = now - self._last_measurement
        if self._latched is None and silent_for > self._params['measurement_timeout_s'] and \
                self.mode in (ControllerState.MODE_RUNNING, ControllerState.MODE_TIMEOUT):
            header = DutyCycles().header
            header.stamp = self.get_clock().now().to_msg()
            self._hold(ControllerState.MODE_TIMEOUT, header)
            if silent_for < 1e6:
                self.diagnostics.message = (f'valves closed: no valid measurement for '
                                            f'{silent_for * 1e3:.0f} ms')

    def _check_reference_sources(self):
        sources = other_publishers(self, Topics.REFERENCE_ANGLES)
        self.diagnostics.values['reference_sources'] = sources
        if sources > 1 and self._latched is None:
            self._latched = ControllerState.MODE_FAULT
            self._hold(ControllerState.MODE_FAULT, self._stamped_header())
            self.diagnostics.set(ERROR, f'valves closed: {sources} reference publishers, expected one')
        elif sources <= 1 and self._latched == ControllerState.MODE_FAULT:
            self._latched = None
            self.diagnostics.set(WARN, 'single reference source again: resuming')

    def _stamped_header(self):
        header = DutyCycles().header
        header.stamp = self.get_clock().now().to_msg()
        return header

    # -- services -------------------------------------------------------------
    def _on_estop(self, request, response):
        self._latched = ControllerState.MODE_ESTOP
        self._hold(ControllerState.MODE_ESTOP, self._stamped_header())
        response.success, response.message = True, 'emergency stop latched: valves closed until ~/reset'
        return response

    def _on_reset(self, request, response):
        if self._latched == ControllerState.MODE_ESTOP:
            self._latched = None
            self._restart()
            self._set_mode(ControllerState.MODE_WAITING, WARN, 'emergency stop reset: resuming')
            response.success, response.message = True, 'emergency stop cleared'
        else:
            response.success, response.message = False, 'no emergency stop latched'
        return response

    def close(self):
        """Last words: valves closed (if this never arrives, the plant's command
        timeout closes them)."""
        self._duty_pub.publish(DutyCycles(header=self._stamped_header(), f1=0.0, f2=0.0))


def main(argv=None):
    raise SystemExit(run(ControllerNode, argv))


if __name__ == '__main__':
    main()
