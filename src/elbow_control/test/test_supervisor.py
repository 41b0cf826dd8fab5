"""elbow_control.supervisor: every mode and transition of the controller's supervisor, on a
FakeClock and a fake graph (``publishers(topic)``), so every time-dependent rule is driven
deterministically: nothing here waits on a wall clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from elbow_common.clock import FakeClock
from elbow_common.params import defaults
from elbow_common.sources import Publisher
from elbow_common.stamps import split_ns, stamp_seconds
from elbow_common.status import ERROR, OK, WARN
from elbow_control.control_law import ElbowController
from elbow_control.pid import Pid
from elbow_control.supervisor import (ESTOP, FAULT, MODE_NAMES, RUNNING, SENSOR_CONFLICT_CLEAR_S,
                                      TIMEOUT, WAITING, ControllerSupervisor, Cycle,
                                      controller_params, gains_from)
from elbow_fk import kinematics

GEOM = kinematics.Geometry.from_yaml()
R = math.radians
MEAS, REF = 'elbow_angles', 'reference_angles'
FK = b'\x01' * 16       # the genuine fk_node's publisher GID
ROGUE = b'\x02' * 16    # a second publisher of measurements
REFERENCE = b'\x03' * 16
SECOND_REFERENCE = b'\x04' * 16
POSE = (0.0, R(40.0))
PERIOD = 0.001


class Graph:
    """The fake ROS graph: publishers per topic, edited by the tests."""

    def __init__(self):
        self.topics = {MEAS: [Publisher(FK, '/fk_node')],
                       REF: [Publisher(REFERENCE, '/reference_node')]}

    def __call__(self, topic):
        return list(self.topics[topic])

    def add(self, topic, gid, node):
        self.topics[topic].append(Publisher(gid, node))

    def remove(self, topic, gid):
        self.topics[topic] = [p for p in self.topics[topic] if p.gid != gid]


class Rig:
    """A supervisor with its clock and graph; samples stamped at the clock's now + offset."""

    def __init__(self, **overrides):
        self.params = {**defaults(controller_params()), **overrides}
        self.clock = FakeClock()
        self.graph = Graph()
        self.sup = ControllerSupervisor(self.params, GEOM, self.clock, self.graph, MEAS, REF)

    def stamp(self, offset=0.0):
        return split_ns(round((self.clock.stamp_now() + offset) * 1e9))

    def reference(self, theta, phi, source=REFERENCE, offset=0.0):
        return self.sup.on_reference(source, *self.stamp(offset), theta, phi)

    def measure(self, theta, phi, source=FK, offset=0.0):
        return self.sup.on_measurement(source, *self.stamp(offset), theta, phi)

    def change(self, **values):
        self.params.update(values)
        self.sup.parameters_changed(list(values))

    def run(self, seconds, reference=POSE, measured=POSE, reference_every=10, watchdog_every=10):
        """1 kHz measurements, references every ``reference_every`` cycles, the watchdog
        every ``watchdog_every``; ``reference``/``measured`` may be callables of the cycle.
        Returns the measurement cycles (refusals as their reason strings)."""
        cycles = []
        for k in range(round(seconds / PERIOD)):
            self.clock.advance(PERIOD)
            if reference is not None and k % reference_every == 0:
                ref = reference(k) if callable(reference) else reference
                assert self.reference(*ref) is None
            if measured is not None:
                cycles.append(self.measure(*(measured(k) if callable(measured) else measured)))
            if k % watchdog_every == 0:
                self.sup.watchdog()
        return cycles

    def silence(self, seconds, reference=POSE, reference_every=10):
        """No measurements; references go on (unless None); the watchdog at its 10 ms rate.
        Returns what the watchdog answered."""
        answers = []
        for k in range(round(seconds / PERIOD)):
            self.clock.advance(PERIOD)
            if reference is not None and k % reference_every == 0:
                self.reference(*(reference(k) if callable(reference) else reference))
            if k % 10 == 0:
                answers.append(self.sup.watchdog())
        return answers


def running_rig(**overrides) -> Rig:
    rig = Rig(**overrides)
    rig.run(0.3, measured=(POSE[0], POSE[1] - R(1.0)))  # 1 deg error: the integral builds up
    assert rig.sup.mode == RUNNING
    assert all(s.integral != 0.0 for s in rig.sup.law.states)
    return rig


def fresh_first_cycle(cycle: Cycle, params) -> bool:
    """True if ``cycle`` is exactly what freshly built PIDs command on their first update
    for the same errors (nothing from before the outage in it)."""
    gains = gains_from(params)
    for k in range(2):
        expected = Pid(gains).update(-cycle.law.error[k], params['nominal_period_s'],
                                     measurement=cycle.law.measured_length[k])
        if cycle.law.pid[k] != expected:
            return False
    return True


# ------------------------------------------------------------------------ WAITING / RUNNING
def test_waiting_until_a_reference_and_a_measurement_then_running():
    rig = Rig()
    assert rig.sup.mode == WAITING and rig.sup.status[0] == WARN
    rig.clock.advance(PERIOD)
    held = rig.measure(*POSE)
    assert held.mode == WAITING and held.duty == (0.0, 0.0) and not held.mode_changed
    assert held.measured == POSE and held.reference is None and held.law is None
    assert 'waiting for a reference' in rig.sup.status[1]
    assert rig.reference(0.1, R(45.0)) is None
    rig.clock.advance(PERIOD)
    first = rig.measure(*POSE)
    assert first.mode == RUNNING and first.mode_changed and rig.sup.status == (OK, 'tracking the reference')
    assert (first.sec, first.nanosec) == rig.stamp()  # the measurement's stamp, carried
    assert first.duty != (0.0, 0.0)
    rig.clock.advance(PERIOD)
    assert not rig.measure(*POSE).mode_changed


def test_running_is_the_control_law_on_the_stamp_periods():
    """Once joined, every cycle is ElbowController on (extrapolated reference, measurement)
    with dt = the difference of the measurement stamps (the nominal period first)."""
    rig = Rig()
    twin = ElbowController(GEOM, gains_from(rig.params))
    rig.reference(*POSE)
    previous = None
    for k, gap in enumerate([1, 1, 2, 1, 3, 1]):  # ms between measurements
        rig.clock.advance(gap * PERIOD)
        measured = (POSE[0] + 0.001 * k, POSE[1] - 0.002 * k)
        cycle = rig.measure(*measured)
        stamp = stamp_seconds(cycle.sec, cycle.nanosec)
        dt = rig.params['nominal_period_s'] if previous is None else stamp - previous
        previous = stamp
        out = twin.update(cycle.reference, measured, dt)
        assert cycle.duty == out.duty and cycle.law.pid == out.pid
    assert cycle.reference == POSE  # a constant reference, caught up at once (measured there)


def test_the_reference_is_extrapolated_along_its_stamps():
    rig = Rig()
    rate = (0.4, -0.3)
    for k in range(3):  # a 100 Hz ramp
        rig.reference(0.2 + rate[0] * 0.01 * k, 0.8 + rate[1] * 0.01 * k)
        rig.clock.advance(0.01)
    rig.sup.resume.max_rate_rad_s = 100.0  # join at once: this test is about the hold
    cycle = rig.measure(0.2, 0.8, offset=-0.005)  # 5 ms after the last reference sample
    assert cycle.reference == pytest.approx((0.2 + 0.4 * 0.025, 0.8 - 0.3 * 0.025), abs=1e-9)


# ------------------------------------------------------------------------ TIMEOUT
def test_measurement_timeout_by_the_watchdog_and_fresh_pid_after():
    rig = running_rig()
    assert rig.silence(0.045) == [None] * 5  # within measurement_timeout_s: nothing
    answers = rig.silence(0.03)
    closed = [a for a in answers if a is not None]
    assert closed and all(c.mode == TIMEOUT and c.duty == (0.0, 0.0) for c in closed)
    assert [c.mode_changed for c in closed] == [True] + [False] * (len(closed) - 1)
    first = closed[0]
    assert (first.sec, first.nanosec) != (0, 0) and 0 <= first.nanosec < 10**9
    assert rig.sup.status == (ERROR, 'valves closed: no valid measurement for more than 50 ms')
    assert all(s.integral == 0.0 for s in rig.sup.law.states)  # nothing kept, nothing integrated
    rig.clock.advance(PERIOD)
    resumed = rig.measure(*POSE)
    assert resumed.mode == RUNNING and resumed.mode_changed and fresh_first_cycle(resumed, rig.params)


def test_measurement_timeout_is_repeated_while_it_lasts_with_a_stable_status():
    rig = running_rig()
    closed, statuses = [], set()
    for k in range(1000):
        rig.clock.advance(PERIOD)
        if k % 10 == 0:
            closed.append(rig.sup.watchdog())
            statuses.add(rig.sup.status)
    closed = [c for c in closed if c is not None]
    assert len(closed) >= 94  # a zero every watchdog tick (a lost best-effort one is made good)
    assert all(c.mode == TIMEOUT and c.duty == (0.0, 0.0) for c in closed)
    assert statuses - {(OK, 'tracking the reference')} == {
        (ERROR, 'valves closed: no valid measurement for more than 50 ms')}  # no running count


def test_no_measurement_timeout_while_waiting():
    rig = Rig()
    assert rig.silence(1.0) == [None] * 100
    assert rig.sup.mode == WAITING


def test_reference_timeout_at_the_next_measurement_with_one_status_change():
    rig = running_rig()
    statuses = []
    cycles = []
    for _ in range(1000):  # references stop; measurements go on
        rig.clock.advance(PERIOD)
        cycles.append(rig.measure(*POSE))
        assert rig.sup.watchdog() is None  # measurements flow: the watchdog has nothing to do
        if not statuses or statuses[-1] != rig.sup.status:
            statuses.append(rig.sup.status)
    running = [c for c in cycles if c.mode == RUNNING]
    timed_out = [c for c in cycles if c.mode == TIMEOUT]
    assert len(running) == pytest.approx(500, abs=12)  # the last reference came <= 10 ms before
    assert cycles[len(running)].mode_changed and all(c.duty == (0.0, 0.0) for c in timed_out)
    assert len(running) + len(timed_out) == 1000
    assert statuses == [(OK, 'tracking the reference'),
                        (ERROR, 'valves closed: no valid reference for more than 500 ms')]
    rig.reference(*POSE)
    rig.clock.advance(PERIOD)
    resumed = rig.measure(*POSE)
    assert resumed.mode == RUNNING and fresh_first_cycle(resumed, rig.params)


def test_only_bad_measurements_close_the_valves_after_the_timeout():
    """Measurements keep coming, all of them refused: as if none came (the node calls the
    watchdog after every refusal)."""
    rig = running_rig()
    answers = []
    for _ in range(100):
        rig.clock.advance(PERIOD)
        assert rig.measure(math.nan, 0.5) == 'non_finite_measurement'
        answers.append(rig.sup.watchdog())
    assert answers[:49] == [None] * 49
    closed = answers[50:]
    assert all(c is not None and c.mode == TIMEOUT and c.duty == (0.0, 0.0) for c in closed)


def test_only_bad_references_close_the_valves_after_the_reference_timeout():
    rig = running_rig()
    cycles = []
    for k in range(700):
        rig.clock.advance(PERIOD)
        if k % 10 == 0:
            assert rig.reference(0.0, R(100.0)) == 'reference_out_of_range'
        cycles.append(rig.measure(*POSE))
    assert all(c.mode == RUNNING and c.reference == POSE for c in cycles[:480])  # the last valid one
    assert all(c.mode == TIMEOUT and c.duty == (0.0, 0.0) for c in cycles[520:])


# ------------------------------------------------------------------------ ESTOP
def test_emergency_stop_latches_until_reset_then_resumes_fresh():
    rig = running_rig()
    stop = rig.sup.emergency_stop()
    assert stop.mode == ESTOP and stop.mode_changed and stop.duty == (0.0, 0.0)
    assert (stop.sec, stop.nanosec) == rig.stamp()  # stamped now
    held = rig.run(1.0)
    assert all(c.mode == ESTOP and c.duty == (0.0, 0.0) for c in held)
    assert rig.sup.status[0] == ERROR and 'emergency stop latched' in rig.sup.status[1]
    assert rig.sup.emergency_stop().mode_changed is False  # a second one: still latched
    assert rig.sup.reset() == (True, 'emergency stop cleared')
    assert rig.sup.mode == ESTOP  # released; the watchdog's cycle says so
    waiting = rig.sup.watchdog()
    assert waiting.mode == WAITING and waiting.mode_changed and waiting.duty == (0.0, 0.0)
    assert rig.sup.status[0] == WARN and 'emergency stop reset' in rig.sup.status[1]
    assert rig.sup.watchdog() is None
    rig.clock.advance(PERIOD)
    resumed = rig.measure(POSE[0], POSE[1] - R(1.0))
    assert resumed.mode == RUNNING and fresh_first_cycle(resumed, rig.params)
    assert rig.sup.reset() == (False, 'nothing latched')


def test_emergency_stop_with_silent_measurements_keeps_commanding_zero():
    rig = running_rig()
    rig.sup.emergency_stop()
    answers = rig.silence(0.2)
    closed = [a for a in answers if a is not None]
    assert len(closed) >= 14 and all(c.mode == ESTOP and not c.mode_changed for c in closed)


# ------------------------------------------------------------------------ FAULT: references
def test_second_reference_source_latches_a_fault_until_reset_with_one_left():
    rig = running_rig()
    rig.graph.add(REF, SECOND_REFERENCE, '/reference_node_2')
    assert rig.reference(*POSE, source=SECOND_REFERENCE) == 'second_source'
    fault = rig.sup.watchdog()
    assert fault.mode == FAULT and fault.mode_changed and fault.duty == (0.0, 0.0)
    assert 'reference_node_2' in rig.sup.status[1] and '~/reset' in rig.sup.status[1]
    assert rig.reference(*POSE) == 'source_conflict'  # the genuine one is refused too
    assert rig.reference(*POSE, source=SECOND_REFERENCE) == 'source_conflict'
    rig.clock.advance(PERIOD)
    assert rig.measure(*POSE).mode == FAULT
    ok, why = rig.sup.reset()
    assert not ok and '2 publishers on reference_angles' in why and 'reference_node_2' in why
    rig.clock.advance(10.0)
    rig.sup.refresh()  # a reference conflict never clears by itself
    assert rig.sup.watchdog().mode == FAULT
    rig.graph.remove(REF, SECOND_REFERENCE)
    rig.sup.refresh()
    assert rig.sup.references.conflict is not None  # still latched: needs the reset
    assert rig.sup.reset() == (True, 'reference conflict cleared')
    waiting = rig.sup.watchdog()
    assert waiting.mode == WAITING and 'reference conflict reset' in rig.sup.status[1]
    assert rig.reference(*POSE) is None
    rig.clock.advance(PERIOD)
    resumed = rig.measure(POSE[0], POSE[1] - R(1.0))
    assert resumed.mode == RUNNING and fresh_first_cycle(resumed, rig.params)


def test_reset_releases_nothing_while_a_reference_conflict_remains():
    rig = running_rig()
    rig.graph.add(REF, SECOND_REFERENCE, '/rogue')
    rig.reference(*POSE, source=SECOND_REFERENCE)
    rig.sup.emergency_stop()
    ok, why = rig.sup.reset()
    assert not ok and 'emergency stop stays latched' in why
    assert rig.sup.estop_latched
    rig.graph.remove(REF, SECOND_REFERENCE)
    assert rig.sup.reset() == (True, 'emergency stop and reference conflict cleared')
    assert rig.sup.watchdog().mode == WAITING


def test_identity_is_the_gid_not_the_node_name():
    rig = running_rig()
    # a publisher that calls itself reference_node: a second source all the same
    rig.graph.add(REF, SECOND_REFERENCE, '/reference_node')
    assert rig.reference(*POSE, source=SECOND_REFERENCE) == 'second_source'
    assert 'two nodes of the same name' in rig.sup.references.describe_conflict()
    # and the genuine GID stays itself whatever name the graph gives it
    rig2 = running_rig()
    rig2.graph.topics[REF] = [Publisher(REFERENCE, '/renamed')]
    assert rig2.reference(*POSE) is None


# ------------------------------------------------------------------------ FAULT: measurements
def test_second_measurement_source_clears_by_itself_once_one_is_left():
    rig = running_rig()
    rig.graph.add(MEAS, ROGUE, '/rogue_fk')
    rig.clock.advance(PERIOD)
    assert rig.measure(*POSE, source=ROGUE) == 'second_source'
    fault = rig.sup.watchdog()
    assert fault.mode == FAULT and 'released once only one' in rig.sup.status[1]
    refused = rig.run(0.2)  # every sample refused, the genuine ones too
    assert set(refused) == {'source_conflict'}
    ok, why = rig.sup.reset()
    assert not ok and 'released by itself' in why
    rig.sup.refresh()
    assert rig.sup.measurements.conflict is not None  # two on the graph: stays
    rig.graph.remove(MEAS, ROGUE)
    rig.clock.advance(0.5)  # the rogue was heard 0.7 s ago (< 1 s)
    rig.sup.refresh()
    assert rig.sup.measurements.conflict is not None and rig.sup.watchdog().mode == FAULT
    rig.clock.advance(SENSOR_CONFLICT_CLEAR_S - 0.7 + 0.01)
    rig.sup.refresh()
    assert rig.sup.measurements.conflict is None
    waiting = rig.sup.watchdog()
    assert waiting.mode == WAITING and waiting.mode_changed
    assert 'measurement source conflict cleared' in rig.sup.status[1]
    rig.reference(*POSE)
    rig.clock.advance(PERIOD)
    resumed = rig.measure(POSE[0], POSE[1] - R(1.0))
    assert resumed.mode == RUNNING and fresh_first_cycle(resumed, rig.params)


def test_a_measurement_conflict_keeps_commanding_zero_while_samples_are_refused():
    rig = running_rig()
    rig.graph.add(MEAS, ROGUE, '/rogue_fk')
    rig.measure(*POSE, source=ROGUE)
    cycles = []
    for k in range(200):
        rig.clock.advance(PERIOD)
        assert rig.measure(*POSE) == 'source_conflict'
        if k % 10 == 0:
            cycles.append(rig.sup.watchdog())
    closed = [c for c in cycles if c is not None]
    assert len(closed) >= 14 and all(c.mode == FAULT and c.duty == (0.0, 0.0) for c in closed)


def test_rogue_stamps_ahead_never_make_the_genuine_samples_out_of_order():
    rig = running_rig()
    rig.graph.add(MEAS, ROGUE, '/fk_node')  # spoofing the name, too
    rig.clock.advance(PERIOD)
    assert rig.measure(*POSE, source=ROGUE, offset=0.005) == 'second_source'
    rig.graph.remove(MEAS, ROGUE)
    rig.clock.advance(SENSOR_CONFLICT_CLEAR_S + 0.01)
    rig.sup.refresh()
    rig.sup.watchdog()
    # the genuine source's next samples are older than the rogue's stamp was: all taken
    assert all(isinstance(c, Cycle) for c in rig.run(0.003))


def test_stamps_are_judged_per_source_when_a_source_takes_over():
    """The expected publisher left (a restarted fk_node: a new GID) and the new one's
    stamps are older than the old one's last: taken, with fresh PIDs and no dt <= 0."""
    rig = running_rig()
    rig.graph.remove(MEAS, FK)
    rig.graph.add(MEAS, ROGUE, '/fk_node')
    rig.sup.refresh()
    rig.clock.advance(PERIOD)
    measured = (POSE[0], POSE[1] - R(1.0))
    cycle = rig.measure(*measured, source=ROGUE, offset=-0.02)
    assert isinstance(cycle, Cycle) and cycle.mode == RUNNING and not cycle.mode_changed
    assert fresh_first_cycle(cycle, rig.params)
    # and the gentle return starts again at the new source's pose
    step = rig.params['resume_max_rate_rad_s'] * rig.params['nominal_period_s']
    assert rig.sup.resume.joining and cycle.reference == pytest.approx((POSE[0], measured[1] + step))
    rig.clock.advance(PERIOD)
    assert rig.measure(*measured, source=ROGUE, offset=-0.02).mode == RUNNING


@pytest.mark.parametrize('sec,nanosec,reason', [
    (1_000_000, 1_000_000_000, 'invalid_stamp'), (1_000_000, 2**32 - 1, 'invalid_stamp'),
    (0, 5, 'unstamped'), (-3, 0, 'unstamped'),
])
def test_malformed_stamps_are_refused(sec, nanosec, reason):
    rig = running_rig()
    assert rig.sup.on_measurement(FK, sec, nanosec, *POSE) == reason
    assert rig.sup.on_reference(REFERENCE, sec, nanosec, *POSE) == reason


def test_stamp_age_lead_and_order_are_refused():
    rig = running_rig()
    assert rig.measure(*POSE, offset=-0.101) == 'stamp_too_old'
    assert rig.measure(*POSE, offset=0.011) == 'stamp_from_future'
    assert rig.measure(*POSE, offset=-0.002) == 'out_of_order'
    assert rig.measure(*POSE) == 'out_of_order'  # the same stamp as the last one
    assert rig.reference(*POSE, offset=-0.501) == 'stamp_too_old'  # reference_timeout_s
    assert rig.reference(*POSE, offset=-0.3) == 'out_of_order'
    assert rig.reference(*POSE, offset=0.011) == 'stamp_from_future'


@pytest.mark.parametrize('measured,reason', [
    ((math.nan, 0.5), 'non_finite_measurement'), ((0.0, math.inf), 'non_finite_measurement'),
    ((0.0, R(92.1)), 'measurement_out_of_range'), ((R(-72.1), 0.5), 'measurement_out_of_range'),
])
def test_bad_measurements_are_refused_and_change_nothing(measured, reason):
    rig, twin = running_rig(), running_rig()
    rig.clock.advance(PERIOD)
    twin.clock.advance(PERIOD)
    assert rig.measure(*measured) == reason
    for r in (rig, twin):
        r.clock.advance(PERIOD)
    a, b = rig.measure(*POSE), twin.measure(*POSE)
    assert a.law.pid == b.law.pid and a.duty == b.duty  # as if it never came
    assert rig.sup.mode == RUNNING


def test_measurements_within_the_tolerance_outside_the_range_are_used():
    rig = running_rig()
    rig.clock.advance(PERIOD)
    assert isinstance(rig.measure(0.0, R(91.9)), Cycle)


@pytest.mark.parametrize('reference,reason', [
    ((math.nan, 0.5), 'non_finite_reference'), ((0.0, -math.inf), 'non_finite_reference'),
    ((0.0, R(90.0) + 1e-9), 'reference_out_of_range'), ((R(70.5), 0.5), 'reference_out_of_range'),
])
def test_bad_references_are_refused_and_the_last_valid_one_kept(reference, reason):
    rig = running_rig()
    rig.clock.advance(PERIOD)
    assert rig.reference(*reference) == reason
    assert rig.sup.reference == POSE
    rig.clock.advance(PERIOD)
    assert rig.measure(*POSE).reference == POSE


def test_a_reference_on_the_joint_limits_is_taken():
    rig = Rig()
    assert rig.reference(R(70.0), R(90.0)) is None and rig.reference(R(-70.0), 0.0, offset=0.001) is None


# ------------------------------------------------------------------------ fresh PID
OUTAGES = {
    'measurement timeout': lambda rig: rig.silence(0.2),
    'reference timeout': lambda rig: rig.run(0.7, reference=None, measured=POSE),
    'emergency stop': lambda rig: (rig.sup.emergency_stop(), rig.run(0.2), rig.sup.reset(),
                                   rig.sup.watchdog()),
    'reference conflict': lambda rig: (
        rig.graph.add(REF, SECOND_REFERENCE, '/x'), rig.reference(*POSE, source=SECOND_REFERENCE),
        rig.sup.watchdog(), rig.run(0.2, reference=None), rig.graph.remove(REF, SECOND_REFERENCE),
        rig.sup.reset(), rig.sup.watchdog()),
    'measurement conflict': lambda rig: (
        rig.graph.add(MEAS, ROGUE, '/x'), rig.measure(*POSE, source=ROGUE, offset=0.0001),
        rig.sup.watchdog(), rig.graph.remove(MEAS, ROGUE), rig.silence(1.1), rig.sup.refresh(),
        rig.sup.watchdog()),
}


@pytest.mark.parametrize('outage', sorted(OUTAGES))
def test_every_outage_ends_with_a_fresh_pid(outage):
    rig = running_rig()
    OUTAGES[outage](rig)
    assert rig.sup.mode != RUNNING
    assert all(s.integral == 0.0 and s.previous_measurement is None for s in rig.sup.law.states)
    rig.reference(*POSE)
    rig.clock.advance(PERIOD)
    resumed = rig.measure(POSE[0], POSE[1] - R(1.0))
    assert resumed.mode == RUNNING and resumed.mode_changed
    assert fresh_first_cycle(resumed, rig.params), outage


# ------------------------------------------------------------------------ gentle return
def piston_speed_bound(rate_rad_s: float) -> float:
    """The fastest any piston moves [m/s] when each joint moves at most ``rate_rad_s``:
    max over the workspace of |dl_i/dtheta| + |dl_i/dphi| (0.25 deg grid), times the rate."""
    grid = np.radians(np.arange(-70.0, 70.001, 0.25)), np.radians(np.arange(0.0, 90.001, 0.25))
    theta, phi = np.meshgrid(*grid)
    jac = kinematics.jacobian(GEOM, theta.ravel(), phi.ravel())
    return float(np.max(np.abs(jac).sum(axis=-1))) * rate_rad_s


class IntegratorArm:
    """The valves' first-order model: each rod moves at duty x its full-duty speed (60 mm/s
    extending, 79 mm/s retracting, the shipped plant's no-load speeds); the pose is the
    exact FK of the rod lengths. Enough to see what the duty does after a resume."""

    def __init__(self, pose):
        self.lengths = np.array(kinematics.inverse_kinematics_single(GEOM, *pose))
        self.pose = np.array(pose, dtype=float)

    def step(self, duty, dt):
        duty = np.asarray(duty)
        self.lengths = self.lengths + np.where(duty > 0, 0.060, 0.079) * duty * dt
        self.pose = kinematics.forward_kinematics(GEOM, self.lengths, initial=self.pose)


def outage_and_return(resume_rate: float):
    """The arm holds at A while measurements stop for 2 s and the reference moves on to B;
    then control resumes. Returns the resumed cycles and the arm's rod speeds."""
    a, b = (0.0, R(10.0)), (R(40.0), R(70.0))
    rig = Rig(resume_max_rate_rad_s=3.0)
    rig.change(resume_max_rate_rad_s=resume_rate)
    arm = IntegratorArm(a)
    rig.run(0.3, reference=a, measured=a)
    rig.silence(2.0, reference=lambda k: a if k < 500 else b)  # the reference moved on
    assert rig.sup.mode == TIMEOUT
    cycles, speeds = [], []
    for k in range(3000):
        rig.clock.advance(PERIOD)
        if k % 10 == 0:
            rig.reference(*b)
        cycle = rig.measure(*arm.pose)
        before = arm.lengths
        arm.step(cycle.duty, PERIOD)
        cycles.append(cycle)
        speeds.append((arm.lengths - before) / PERIOD)
    return cycles, np.array(speeds)


def test_gentle_return_after_a_two_second_outage():
    rate = defaults(controller_params())['resume_max_rate_rad_s']
    cycles, arm_speed = outage_and_return(rate)
    assert cycles[0].mode_changed and all(c.mode == RUNNING for c in cycles)
    tracked = np.array([c.reference for c in cycles])
    # it starts at the measured pose (A), one step of the rate away at most
    assert np.all(np.abs(tracked[0] - (0.0, R(10.0))) <= rate * PERIOD + 1e-12)
    # and approaches B at no more than the rate on each joint
    stamps = np.array([stamp_seconds(c.sec, c.nanosec) for c in cycles])
    joint_speed = np.abs(np.diff(tracked, axis=0)) / np.diff(stamps)[:, None]
    assert np.max(joint_speed) <= rate * (1 + 1e-6)
    assert tracked[-1] == pytest.approx((R(40.0), R(70.0)))  # and has joined it
    # the pistons: the IK of the tracked reference moves within the bound
    lengths = kinematics.inverse_kinematics(GEOM, tracked[:, 0], tracked[:, 1])
    piston_speed = np.abs(np.diff(lengths, axis=0)) / np.diff(stamps)[:, None]
    bound = piston_speed_bound(rate)
    assert np.max(piston_speed) <= bound * 1.001
    # the duty stays far from saturation, and the arm follows within the bound (+ 10 %)
    duty = np.array([c.duty for c in cycles])
    assert np.max(np.abs(duty)) < 0.5
    assert np.max(np.abs(arm_speed)) < 1.1 * bound
    print(f'\ngentle return at {rate} rad/s: tracked reference piston speed max '
          f'{np.max(piston_speed) * 1e3:.2f} mm/s (bound {bound * 1e3:.2f} mm/s), arm rods '
          f'{np.max(np.abs(arm_speed)) * 1e3:.2f} mm/s, |duty| max {np.max(np.abs(duty)):.3f}')


def test_without_the_gentle_return_the_same_outage_is_a_lurch():
    """The same outage joined at 3 rad/s (the parameter's maximum): the duty saturates and
    the rods run at full speed: what the test above rules out."""
    cycles, arm_speed = outage_and_return(3.0)
    duty = np.array([c.duty for c in cycles])
    assert np.max(np.abs(duty)) == 1.0
    assert np.max(np.abs(arm_speed)) > 0.055


# ------------------------------------------------------------------------ gains at run time
def test_gain_changes_while_running_cause_no_bump():
    """A constant 1 deg flexion error, no saturation, a constant measurement (derivative 0):
    ki 50 -> 100 then kp 100 -> 150 mid-run. The ki change is exactly continuous (the
    integral term carries on, only its rate changes); the kp change moves the duty by
    exactly dkp * error once; nothing else jumps."""
    rig = Rig(kp=100.0, ki=50.0)
    measured = (POSE[0], POSE[1] - R(1.0))
    cycles = rig.run(0.3, measured=measured)  # joined after 50 ms at 0.35 rad/s
    cycles = cycles[100:]
    for name, value in (('ki', 100.0), ('kp', 150.0)):
        rig.change(**{name: value})
        cycles += rig.run(0.1, measured=measured)
    assert all(c.mode == RUNNING for c in cycles)
    rates, kp_jumps = set(), []
    for a, b in zip(cycles, cycles[1:]):
        dt = stamp_seconds(b.sec, b.nanosec) - stamp_seconds(a.sec, a.nanosec)
        for i in range(2):
            e = -b.law.error[i]
            pa, pb = a.law.pid[i], b.law.pid[i]
            assert not pb.saturated and abs(e) > 1e-4 and pb.d == 0.0
            rates.add(round((pb.i - pa.i) / (e * dt), 6))
            assert pb.u - pa.u == pytest.approx((pb.p - pa.p) + (pb.i - pa.i), abs=1e-12)
            if abs(pb.p - pa.p) > 1e-12:
                kp_jumps.append((pb.p - pa.p, e))
    assert rates == {50.0, 100.0}
    assert len(kp_jumps) == 2  # one step, two pistons
    for dp, e in kp_jumps:
        assert dp == pytest.approx((150.0 - 100.0) * e, rel=1e-9)


# ------------------------------------------------------------------------ parameters
def test_parameters_changed_follows_the_extrapolation():
    rig = Rig()
    rig.sup.resume.max_rate_rad_s = 100.0
    rig.reference(0.0, 0.5)
    rig.clock.advance(0.01)
    rig.reference(0.01, 0.5)  # 1 rad/s on theta
    rig.clock.advance(0.005)
    assert rig.measure(0.0, 0.5).reference == pytest.approx((0.015, 0.5))
    rig.change(reference_extrapolation_s=0.0)
    rig.clock.advance(0.001)
    assert rig.measure(0.0, 0.5).reference == (0.01, 0.5)  # held
    rig.change(reference_extrapolation_s=0.02, reference_max_rate_rad_s=0.5)
    rig.clock.advance(0.004)
    rig.reference(0.02, 0.5)  # 1 rad/s: now a step for the new limit
    rig.clock.advance(0.001)
    assert rig.measure(0.0, 0.5).reference == (0.02, 0.5)


def test_parameters_changed_follows_the_resume_rate():
    rig = Rig()
    rig.change(resume_max_rate_rad_s=0.1)
    rig.reference(0.5, 0.5)
    rig.clock.advance(PERIOD)
    first = rig.measure(0.0, 0.5)
    assert first.reference == pytest.approx((0.1 * rig.params['nominal_period_s'], 0.5))


def test_parameters_changed_follows_the_stamp_limits():
    rig = running_rig()
    rig.clock.advance(0.06)
    assert isinstance(rig.measure(*POSE, offset=-0.05), Cycle)  # 50 ms old: within 100 ms
    rig.change(max_stamp_age_s=0.02)
    rig.clock.advance(0.06)
    assert rig.measure(*POSE, offset=-0.03) == 'stamp_too_old'
    assert isinstance(rig.measure(*POSE, offset=-0.01), Cycle)
    rig.clock.advance(0.01)
    assert isinstance(rig.measure(*POSE, offset=0.005), Cycle)  # within the 10 ms lead
    rig.change(max_stamp_lead_s=0.001)
    rig.clock.advance(0.01)
    assert rig.measure(*POSE, offset=0.005) == 'stamp_from_future'
    assert rig.reference(*POSE, offset=0.005) == 'stamp_from_future'
    rig.clock.advance(0.3)
    assert rig.reference(*POSE, offset=-0.15) is None  # within reference_timeout_s = 0.5 s
    rig.change(reference_timeout_s=0.1)
    rig.clock.advance(0.3)
    assert rig.reference(*POSE, offset=-0.15) == 'stamp_too_old'  # the reference's age limit


def test_tightened_timeouts_apply_at_once():
    rig = running_rig()
    rig.change(measurement_timeout_s=0.01)
    answers = rig.silence(0.021)
    assert answers[1] is not None and answers[1].mode == TIMEOUT  # 11 ms after the last
    assert 'more than 10 ms' in rig.sup.status[1]
    rig = running_rig()
    rig.change(reference_timeout_s=0.1)
    cycles = rig.run(0.2, reference=None)
    assert cycles[120].mode == TIMEOUT


# ------------------------------------------------------------------------ stamps of its own
def test_the_supervisors_own_cycles_are_stamped_now_and_never_disorder_the_driver():
    """The watchdog's zero is stamped now, newer than a late measurement still to come;
    the driver takes the late measurement's real command all the same (it never judges a
    closing command's order: elbow_driver CommandGuard)."""
    from elbow_driver.command_guard import CommandGuard, guard_params

    rig = running_rig()
    duty_gid = b'\x09' * 16
    guard = CommandGuard(PERIOD, defaults(guard_params()), rig.clock,
                         lambda: [Publisher(duty_gid, '/controller_node')])
    late_stamp = rig.stamp(PERIOD)  # a measurement taken now, delivered 60 ms late
    rig.clock.advance(PERIOD)
    assert guard.on_command(duty_gid, *rig.stamp(), 0.2, 0.2) is None
    rig.silence(0.06)
    zero = rig.sup.watchdog()
    assert zero.mode == TIMEOUT and (zero.sec, zero.nanosec) == rig.stamp()
    assert stamp_seconds(zero.sec, zero.nanosec) > stamp_seconds(*late_stamp)
    assert guard.on_command(duty_gid, zero.sec, zero.nanosec, *zero.duty) is None
    late = rig.sup.on_measurement(FK, *late_stamp, *POSE)
    assert late.mode == RUNNING and (late.sec, late.nanosec) == late_stamp
    assert guard.on_command(duty_gid, late.sec, late.nanosec, *late.duty) is None  # not out of order
    for cycle in (zero, rig.sup.emergency_stop()):
        assert cycle.sec > 0 and 0 <= cycle.nanosec < 10**9


def test_mode_names_cover_every_mode():
    assert set(MODE_NAMES) == {WAITING, RUNNING, TIMEOUT, ESTOP, FAULT}
