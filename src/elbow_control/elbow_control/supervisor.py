"""The controller's supervisor: when the two PIDs may drive the valves. No ROS import; the
clock is injected, so tests drive time (elbow_control/test/test_supervisor.py).

controller_node hands it every reference and measurement sample and calls ``watchdog`` at
a fixed rate (and after every refused sample, a reset or a graph refresh); it answers with
a ``Cycle``: the mode, the duty cycles to publish and what they came from. The valves are
closed (f = 0: the pistons hold) whenever it cannot control safely, with the reason in
``status`` and the mode:

* WAITING: no valid reference or measurement yet, or a latch was just released;
* TIMEOUT: measurements stopped for ``measurement_timeout_s`` (seen by ``watchdog``), or
  references for ``reference_timeout_s`` (seen at the next measurement);
* ESTOP: an emergency stop is latched, until ``reset``;
* FAULT: two sources of measurements (released by itself once only one publisher has been
  left for ``SENSOR_CONFLICT_CLEAR_S``, checked by ``refresh``, as ``SourceGuard``
  documents for sensors) or of references (latched until ``reset``, refused while two
  publishers remain). A source is a DDS publisher GID, never a node name.

Every return to RUNNING starts from a fresh PID (nothing integrated while it was not
running) and with ``GentleReturn``: the tracked reference starts at the measured pose and
joins the live one at ``resume_max_rate_rad_s`` per joint, so no fault ends in a lurch. A
change of measurement source (the expected publisher left and another took over, with its
own stamps) is such a restart too.

Stamps. A cycle answering a measurement carries that measurement's stamp. A cycle the
supervisor makes itself (``watchdog``, ``emergency_stop``) is a closing command (f = 0)
stamped with the clock's now; it can be newer than the next measurement-stamped command,
which is why the driver never judges a closing command's order nor lets it advance its
stamp history (elbow_driver ``CommandGuard``): the next real command is never refused as
out of order because of it. Status messages name a cause, never a running count, so they
change only when the cause does (each change is logged and published at once).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

from elbow_common.hazards import MAX_ROD_SPEED_M_S, travel_mm
from elbow_common.params import Param
from elbow_common.sources import Publisher, SourceGuard
from elbow_common.stamps import StampGuard, split_ns, stamp_params, stamp_seconds
from elbow_common.status import ERROR, OK, WARN
from elbow_control.control_law import ControlOutput, ElbowController, GentleReturn, ReferenceExtrapolator
from elbow_control.pid import ANTIWINDUP_MODES, PidGains
from elbow_fk import kinematics

WAITING, RUNNING, TIMEOUT, ESTOP, FAULT = range(5)  # = elbow_msgs/ControllerState MODE_*
MODE_NAMES = {WAITING: 'waiting', RUNNING: 'running', TIMEOUT: 'timeout', ESTOP: 'emergency stop',
              FAULT: 'fault'}
GAIN_PARAMS = ('kp', 'ki', 'kd', 'derivative_filter_tau_s', 'antiwindup', 'tracking_time_constant_s')
MEASUREMENT_TOLERANCE_RAD = math.radians(2.0)  # measured poses this far outside the joint ranges pass
#: a second measurement source: released once only one publisher has been heard for this long
SENSOR_CONFLICT_CLEAR_S = 1.0


def controller_params() -> list[Param]:
    """The controller's parameters. Gains tuned with the offline closed loop on the shipped
    plant and trapezoid (docs/tuning.md): kp = 1500, ki/kp = 20 1/s, kd = 0 (a PI: the
    derivative only adds noise on this integrating plant), back-calculation Tt = 10 ms."""
    return [
        Param('kp', 1500.0, 'proportional gain [duty per metre of elongation error]; tuned: 1 mm '
              'error -> duty 1.5 (saturates)', (0.0, 10000.0)),
        Param('ki', 30000.0, 'integral gain [duty per metre second]; tuned: ki/kp = 20 1/s '
              '(integral time 50 ms)', (0.0, 100000.0)),
        Param('kd', 0.0, 'derivative gain [duty second per metre]; tuned: 0, the derivative '
              'only adds noise here', (0.0, 100.0)),
        Param('derivative_filter_tau_s', 0.02, 'time constant of the derivative filter [s]; '
              '0 = unfiltered', (0.0, 1.0)),
        Param('antiwindup', 'back_calculation', 'integrator anti-windup scheme',
              choices=ANTIWINDUP_MODES),
        Param('tracking_time_constant_s', 0.01, 'back-calculation tracking time constant Tt [s] '
              '(0 = sqrt(kd/ki), kp/ki if kd = 0); tuned: 0.01 = Ti/5 (the automatic 0.05 s '
              'overshoots a 30 deg step by 1.1 deg, 0.01 s by 0.014 deg)', (0.0, 10.0)),
        Param('measurement_timeout_s', 0.05, 'with no valid measurement for this long the '
              f'valves are closed [s]; safety limit: the rods may travel up to '
              f'{MAX_ROD_SPEED_M_S * 1e3:.0f} mm/s x this at full duty meanwhile '
              f'({travel_mm(0.05):.0f} mm at 0.05 s)', (0.005, 0.1), tighten_only=True),
        Param('reference_timeout_s', 0.5, 'with no valid reference for this long the valves are '
              'closed [s]; also the oldest reference accepted; safety limit', (0.02, 2.0),
              tighten_only=True),
        Param('reference_extrapolation_s', 0.02, 'between reference samples the reference '
              'continues along the slope of the last two for at most this long (first-order '
              'hold: a 100 Hz reference drives the 1 kHz loop without 10 ms steps); 0 = hold '
              'each sample [s]', (0.0, 1.0)),
        Param('reference_max_rate_rad_s', 3.0, 'a reference slope steeper than this on either '
              'axis is a step (step profile, restarted profile): it is held, not continued '
              '[rad/s] (the trapezoids ramp at 0.47-0.70 rad/s)', (0.01, 100.0)),
        Param('resume_max_rate_rad_s', 0.35, 'after any fault, timeout or reset the tracked '
              'reference starts at the measured pose and joins the live one at no more than '
              'this joint speed [rad/s] (20 deg/s); safety limit', (0.01, 3.0), tighten_only=True),
        Param('nominal_period_s', 0.001, 'period assumed for the first cycle after a (re)start [s]',
              (0.0001, 0.1)),
        Param('geometry_file', '', 'mechanism geometry YAML; empty = the shipped one',
              read_only=True),
    ] + stamp_params('measured angles')


def gains_from(params: dict) -> PidGains:
    return PidGains(kp=params['kp'], ki=params['ki'], kd=params['kd'], u_min=-1.0, u_max=1.0,
                    derivative_filter_tau=params['derivative_filter_tau_s'],
                    antiwindup=params['antiwindup'],
                    tracking_time_constant=params['tracking_time_constant_s'])


@dataclass
class Cycle:
    """What the node publishes for one decision: the duty cycles, the mode, and (when the
    PIDs ran) the reference tracked and the law's output."""

    mode: int
    duty: tuple[float, float]
    sec: int
    nanosec: int
    measured: tuple[float, float] | None = None
    reference: tuple[float, float] | None = None
    law: ControlOutput | None = None
    mode_changed: bool = False


class ControllerSupervisor:
    """See the module docstring. ``clock`` has ``stamp_now()`` and ``monotonic()``;
    ``publishers(topic)`` lists the publishers on a topic (for the single-source rule)."""

    def __init__(self, params: dict, geometry: kinematics.Geometry, clock,
                 publishers: Callable[[str], Sequence[Publisher]],
                 measurement_topic: str = 'elbow_angles', reference_topic: str = 'reference_angles'):
        self.params = params
        self.geometry = geometry
        self._clock = clock
        self.law = ElbowController(geometry, gains_from(params))
        self.extrapolator = ReferenceExtrapolator(
            (geometry.theta_limits, geometry.phi_limits),
            params['reference_extrapolation_s'], params['reference_max_rate_rad_s'])
        self.resume = GentleReturn(params['resume_max_rate_rad_s'])
        self.measurements = SourceGuard(
            measurement_topic, StampGuard(params['max_stamp_age_s'], params['max_stamp_lead_s']),
            lambda: publishers(measurement_topic), auto_clear_s=SENSOR_CONFLICT_CLEAR_S)
        self.references = SourceGuard(
            reference_topic, StampGuard(params['reference_timeout_s'], params['max_stamp_lead_s']),
            lambda: publishers(reference_topic))
        self.reference: tuple[float, float] | None = None  # last valid sample
        self._last_reference = -math.inf
        self._last_measurement = -math.inf
        self._previous_stamp: float | None = None
        self._controlled_source: bytes | None = None  # the measurement source the PIDs ran on
        self._released = ''  # what reset() or refresh() released, for the WAITING status
        self.mode = WAITING
        self.estop_latched = False
        self.status = (WARN, 'valves closed: waiting for reference and measurement')
        (self._th_lo, self._th_hi), (self._ph_lo, self._ph_hi) = (geometry.theta_limits,
                                                                  geometry.phi_limits)

    # ---------------------------------------------------------------- parameters
    def parameters_changed(self, names) -> None:
        """Follow run-time parameter changes (already accepted by the node). The timeouts and
        nominal_period_s are read from ``params`` at each use."""
        p = self.params
        self.extrapolator.max_horizon_s = p['reference_extrapolation_s']
        self.extrapolator.max_rate_rad_s = p['reference_max_rate_rad_s']
        self.resume.max_rate_rad_s = p['resume_max_rate_rad_s']
        self.measurements.set_stamp_limits(p['max_stamp_age_s'], p['max_stamp_lead_s'])
        self.references.set_stamp_limits(p['reference_timeout_s'], p['max_stamp_lead_s'])
        if any(n in GAIN_PARAMS for n in names):
            self.law.set_gains(gains_from(p))  # bumpless in ki: the integral term is kept

    # ---------------------------------------------------------------- inputs
    def on_reference(self, source: bytes, sec: int, nanosec: int, theta: float, phi: float,
                     sequence: int | None = None) -> str | None:
        """A reference sample; None if taken, else the reason it was refused. ``source``:
        the publisher's GID, ``sequence``: the writer's sequence number (SourceGuard)."""
        clock = self._clock
        reason = self.references.admit(source, sec, nanosec, clock.stamp_now(), clock.monotonic(),
                                       sequence=sequence)
        if reason is None and not (math.isfinite(theta) and math.isfinite(phi)):
            reason = 'non_finite_reference'
        if reason is None and not (self._th_lo <= theta <= self._th_hi
                                   and self._ph_lo <= phi <= self._ph_hi):
            reason = 'reference_out_of_range'
        if reason:
            return reason
        self.reference = (theta, phi)
        self.extrapolator.add(stamp_seconds(sec, nanosec), theta, phi)
        self._last_reference = clock.monotonic()
        return None

    def on_measurement(self, source: bytes, sec: int, nanosec: int, theta: float,
                       phi: float, sequence: int | None = None) -> Cycle | str:
        """A measured pose: the cycle to publish, or the reason the sample was refused (a
        refused sample from a second source also ends in a FAULT cycle, published by
        ``watchdog``, which the node calls after every refusal; nothing else is published
        for a refused sample)."""
        clock = self._clock
        reason = self.measurements.admit(source, sec, nanosec, clock.stamp_now(), clock.monotonic(),
                                         sequence=sequence)
        if reason is None and not (math.isfinite(theta) and math.isfinite(phi)):
            reason = 'non_finite_measurement'
        tol = MEASUREMENT_TOLERANCE_RAD
        if reason is None and not (self._th_lo - tol <= theta <= self._th_hi + tol
                                   and self._ph_lo - tol <= phi <= self._ph_hi + tol):
            reason = 'measurement_out_of_range'
        if reason:
            return reason
        self._last_measurement = clock.monotonic()
        return self._control(source, sec, nanosec, (theta, phi))

    def _blocking_mode(self) -> tuple[int, str] | None:
        """(mode, reason) when the PIDs may not run whatever the inputs, else None."""
        if self.estop_latched:
            return ESTOP, 'emergency stop latched (call ~/reset to release)'
        for guard in (self.measurements, self.references):
            if guard.conflict is not None:
                tail = ('; call ~/reset once only one is left' if guard is self.references
                        else '; released once only one has been left for '
                             f'{SENSOR_CONFLICT_CLEAR_S:g} s')
                return FAULT, guard.describe_conflict() + tail
        return None

    def _control(self, source: bytes, sec: int, nanosec: int, measured: tuple[float, float]) -> Cycle:
        blocked = self._blocking_mode()
        if blocked is not None:
            return self._hold(blocked[0], blocked[1], sec, nanosec, measured)
        if self.reference is None:
            return self._hold(WAITING, 'waiting for a reference', sec, nanosec, measured)
        timeout = self.params['reference_timeout_s']
        if self._clock.monotonic() - self._last_reference > timeout:
            return self._hold(TIMEOUT, f'no valid reference for more than {timeout * 1e3:.0f} ms',
                              sec, nanosec, measured)
        stamp = stamp_seconds(sec, nanosec)
        changed = self.mode != RUNNING
        if changed or source != self._controlled_source:
            # a (re)start, or another sensor took over with stamps of its own: fresh PIDs
            # (and a dt that never spans two sources), joining the reference gently
            self._restart()
            self.resume.start(measured)
            self._controlled_source = source
        if changed:
            self.mode = RUNNING
            self._released = ''
            self.status = (OK, 'tracking the reference')
        dt = self.params['nominal_period_s'] if self._previous_stamp is None else stamp - self._previous_stamp
        self._previous_stamp = stamp
        reference = self.resume(self.extrapolator.at(stamp), dt)
        out = self.law.update(reference, measured, dt)
        return Cycle(RUNNING, out.duty, sec, nanosec, measured, reference, out, changed)

    def _restart(self) -> None:
        self.law.reset()
        self._previous_stamp = None

    def _hold(self, mode: int, reason: str, sec: int, nanosec: int,
              measured: tuple[float, float] | None = None) -> Cycle:
        """Valves closed, and why."""
        changed = mode != self.mode
        if changed:
            self._restart()
            self.mode = mode
            if mode in (ESTOP, FAULT):
                self._released = ''  # a release says what it released, not an older one
        self.status = (WARN if mode == WAITING else ERROR, f'valves closed: {reason}')
        return Cycle(mode, (0.0, 0.0), sec, nanosec, measured, self.reference, None, changed)

    def _now_stamp(self) -> tuple[int, int]:
        """(sec, nanosec) of the clock's now, for the cycles the supervisor makes itself."""
        return split_ns(round(self._clock.stamp_now() * 1e9))

    # ---------------------------------------------------------------- time
    def watchdog(self) -> Cycle | None:
        """Call at a fixed rate (a fifth of the measurement timeout), after every refused
        sample, after ``reset`` and after ``refresh``. A hold cycle (stamped now) when the
        valves must be closed now: a latch or a source conflict began, a latch was
        released (WAITING), or no valid measurement has come for ``measurement_timeout_s``
        while the valves are not otherwise known closed (repeated at every call while it
        lasts: a lost best-effort zero is made good at the next tick). Else None."""
        silent = (self._clock.monotonic() - self._last_measurement
                  > self.params['measurement_timeout_s'])
        blocked = self._blocking_mode()
        if blocked is not None:
            if self.mode != blocked[0] or silent:
                return self._hold(blocked[0], blocked[1], *self._now_stamp())
            self.status = (ERROR, f'valves closed: {blocked[1]}')
            return None
        if self.mode in (ESTOP, FAULT):  # its latch or conflict was released
            released = self._released or 'measurement source conflict cleared'
            return self._hold(WAITING, f'{released}; resuming with the next valid samples',
                              *self._now_stamp())
        if silent and self.mode != WAITING:
            timeout = self.params['measurement_timeout_s']
            return self._hold(TIMEOUT, f'no valid measurement for more than {timeout * 1e3:.0f} ms',
                              *self._now_stamp())
        return None

    def refresh(self) -> None:
        """Low-rate housekeeping (with diagnostics): re-read the sources on the graph; a
        measurement conflict is released here once it is over (then call ``watchdog``)."""
        now = self._clock.monotonic()
        self.measurements.refresh(now)
        self.references.refresh(now)

    # ---------------------------------------------------------------- latches
    def emergency_stop(self) -> Cycle:
        self.estop_latched = True
        return self._hold(ESTOP, 'emergency stop latched (call ~/reset to release)',
                          *self._now_stamp())

    def reset(self) -> tuple[bool, str]:
        """Release a latched emergency stop and a resolved reference conflict (both, or
        neither: nothing is released while a reference conflict is still present). Control
        resumes, gently, with the next valid samples; call ``watchdog`` for the WAITING
        cycle that says so."""
        reference_conflict = self.references.conflict is not None
        if not self.estop_latched and not reference_conflict:
            if self.measurements.conflict is not None:
                return False, ('nothing to reset: the measurement source conflict is released '
                               f'by itself once only one publisher has been left for '
                               f'{SENSOR_CONFLICT_CLEAR_S:g} s')
            return False, 'nothing latched'
        why_not = self.references.reset()
        if why_not:
            kept = ' (the emergency stop stays latched too)' if self.estop_latched else ''
            return False, f'reference conflict still present: {why_not}{kept}'
        released = [what for what, latched in (('emergency stop', self.estop_latched),
                                               ('reference conflict', reference_conflict)) if latched]
        self.estop_latched = False
        self._released = ' and '.join(released) + ' reset'
        return True, ' and '.join(released) + ' cleared'
