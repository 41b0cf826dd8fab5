"""controller_node in-process: raw CDR in and out, stamps and frames, rejections in
/diagnostics, the services, controller_state decimation, parameters at start-up and at
run time. The node runs on a FakeClock (stamps and timeouts), so nothing here depends on
how fast the machine is: each test publishes one message and spins until it was handled."""

from __future__ import annotations

import math
import struct
from contextlib import contextmanager

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from elbow_msgs.msg import ControllerState, DutyCycles, ElbowAngles, Topics
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import qos_profile_sensor_data
from std_srvs.srv import Trigger

from elbow_common.clock import FakeClock
from elbow_common.dds import publishers_on
from elbow_common.params import ConfigError
from elbow_common.stamps import split_ns
from elbow_common.status import ERROR, WARN, level_of
from elbow_common.testing import InProcess
from elbow_common.wire import CDR_LE, Encoder, decode
from elbow_control.controller_node import ControllerNode
from elbow_control.supervisor import ESTOP, FAULT, RUNNING, TIMEOUT, WAITING
from elbow_fk import kinematics

R = math.radians
POSE = (0.1, R(40.0))
NAME = 'controller_node'


class Bench:
    """The node under test and the rest of the graph played by a probe node."""

    def __init__(self, ros: InProcess, node: ControllerNode, clock: FakeClock):
        self.ros, self.node, self.clock = ros, node, clock
        self.probe = ros.probe()
        self.encoder = Encoder('elbow_base')
        self.measurements = self.probe.create_publisher(ElbowAngles, Topics.MEASURED_ANGLES,
                                                        qos_profile_sensor_data)
        self.references = self.probe.create_publisher(ElbowAngles, Topics.REFERENCE_ANGLES, 10)
        self.duties = []  # decoded raw CDR
        self.states: list[ControllerState] = []
        self.diagnostics: list = []
        self.probe.create_subscription(DutyCycles, Topics.DUTY_CYCLES,
                                       lambda data: self.duties.append(decode(data)),
                                       qos_profile_sensor_data, raw=True)
        self.probe.create_subscription(ControllerState, Topics.CONTROLLER_STATE,
                                       self.states.append, 100)
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        ros.spin_until(lambda: all(p.get_subscription_count() for p in (
            self.measurements, self.references)) and node.count_subscribers(Topics.DUTY_CYCLES)
            and node.count_subscribers(Topics.CONTROLLER_STATE), what='discovery')

    def _on_diagnostics(self, msg):
        self.diagnostics += [s for s in msg.status if s.name == NAME]

    def stamp(self, offset=0.0):
        return split_ns(round((self.clock.stamp_now() + offset) * 1e9))

    def _send(self, publisher, kind, data: bytes):
        before = self.node.received[kind]
        publisher.publish(data)
        self.ros.spin_until(lambda: self.node.received[kind] > before, what=f'the {kind} handled')

    def reference(self, theta, phi, offset=0.0, stamp=None, publisher=None):
        data = self.encoder.encode(*(stamp or self.stamp(offset)), theta, phi)
        self._send(publisher or self.references, 'references', data)

    def measure(self, theta, phi, offset=0.0, stamp=None, publisher=None, raw=None):
        """One measurement; returns the duty cycles it caused (None if none)."""
        before = len(self.duties)
        rejected = sum(self.node.diagnostics.rejected.values())
        data = raw if raw is not None else self.encoder.encode(
            *(stamp or self.stamp(offset)), theta, phi)
        self._send(publisher or self.measurements, 'measurements', data)
        if sum(self.node.diagnostics.rejected.values()) > rejected and self.node.supervisor.mode != FAULT:
            return None
        self.ros.spin_until(lambda: len(self.duties) > before, what='a duty cycle')
        return self.duties[before]

    def call(self, service: str):
        return self.ros.call(self.probe, Trigger, f'/{NAME}/{service}', Trigger.Request())

    def set_parameter(self, name, value_type, **value):
        request = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
            type=value_type, **value))])
        return self.ros.call(self.probe, SetParameters, f'/{NAME}/set_parameters', request).results[0]

    def get_parameter(self, name):
        client = self.probe.create_client(GetParameters, f'/{NAME}/get_parameters')
        self.ros.spin_until(client.service_is_ready, what='get_parameters')
        future = client.call_async(GetParameters.Request(names=[name]))
        self.ros.spin_until(future.done, what='get_parameters answered')
        return future.result().values[0]

    def diagnostic(self, condition, what='a /diagnostics status'):
        """The first /diagnostics status of the node from now on for which ``condition``
        holds (its values as a dict)."""
        start = len(self.diagnostics)

        def found():
            for status in self.diagnostics[start:]:
                values = {kv.key: kv.value for kv in status.values}
                if condition(status, values):
                    return status, values
            return None
        return self.ros.spin_until(found, what=what)

    def running(self):
        self.reference(*POSE)
        self.clock.advance(0.001)
        duty = self.measure(POSE[0], POSE[1] - R(0.5))
        assert self.node.supervisor.mode == RUNNING
        return duty


@contextmanager
def controller(*params):
    args = ['--ros-args', '-p', 'diagnostics_period_s:=0.05']
    if not any(p.startswith('state_rate_hz') for p in params):
        args += ['-p', 'state_rate_hz:=0.0']  # a state for every cycle, unless a test decimates
    for p in params:
        args += ['-p', p]
    with InProcess(args) as ros:
        clock = FakeClock()
        node = ros.add(ControllerNode(context=ros.context, clock=clock))
        yield Bench(ros, node, clock)


# ------------------------------------------------------------------------ wiring
def test_measurement_in_duty_and_state_out_with_its_stamp_and_frame():
    with controller() as bench:
        bench.reference(*POSE)
        bench.clock.advance(0.001)
        stamp = bench.stamp()
        duty = bench.measure(POSE[0], POSE[1] - R(0.5), stamp=stamp)
        assert (duty.sec, duty.nanosec) == stamp and duty.frame_id == 'elbow_base'
        assert 0.0 < abs(duty.first) <= 1.0 or 0.0 < abs(duty.second) <= 1.0
        bench.ros.spin_until(lambda: bench.states, what='a controller_state')
        state = bench.states[-1]
        assert (state.header.stamp.sec, state.header.stamp.nanosec) == stamp
        assert state.header.frame_id == 'elbow_base' and state.mode == ControllerState.MODE_RUNNING
        assert (state.measured_theta, state.measured_phi) == (POSE[0], POSE[1] - R(0.5))
        assert list(state.duty) == [duty.first, duty.second]
        lengths = kinematics.inverse_kinematics_single(bench.node.supervisor.geometry,
                                                       POSE[0], POSE[1] - R(0.5))
        assert list(state.measured_length) == pytest.approx(lengths)
        assert list(state.error) == pytest.approx(
            [m - r for m, r in zip(state.measured_length, state.reference_length)])


def test_the_watchdogs_zero_is_stamped_now_in_the_base_frame():
    with controller() as bench:
        bench.running()
        before = len(bench.duties)
        bench.clock.advance(0.06)  # no measurement for 60 ms (of the node's clock)
        bench.ros.spin_until(lambda: len(bench.duties) > before, what="the watchdog's zero")
        zero = bench.duties[before]
        assert (zero.first, zero.second) == (0.0, 0.0) and zero.frame_id == 'elbow_base'
        assert (zero.sec, zero.nanosec) == bench.stamp()
        bench.ros.spin_until(lambda: bench.states[-1].mode == TIMEOUT, what='a TIMEOUT state')
        assert bench.states[-1].header.frame_id == 'elbow_base'
        message = 'valves closed: no valid measurement for more than 50 ms'
        bench.diagnostic(lambda s, v: s.message == message)
        assert bench.node.diagnostics.level == ERROR


# ------------------------------------------------------------------------ rejections
MEASUREMENT_CLASSES = [  # (reason, how to send it)
    ('non_finite_measurement', lambda b: b.measure(math.nan, 0.5)),
    ('non_finite_measurement', lambda b: b.measure(0.0, math.inf)),
    ('measurement_out_of_range', lambda b: b.measure(0.0, R(120.0))),
    ('stamp_from_future', lambda b: b.measure(*POSE, offset=1.0)),
    ('stamp_too_old', lambda b: b.measure(*POSE, offset=-1.0)),
    ('unstamped', lambda b: b.measure(*POSE, stamp=(0, 0))),
    ('invalid_stamp', lambda b: b.measure(*POSE, stamp=(b.stamp()[0], 1_000_000_000))),
    ('out_of_order', lambda b: b.measure(*POSE, offset=-0.0015)),  # older than the last good one
    ('malformed', lambda b: b.measure(0, 0, raw=CDR_LE + struct.pack('<iI', 5, 0))),
]
REFERENCE_CLASSES = [
    ('non_finite_reference', lambda b: b.reference(math.nan, 0.5)),
    ('reference_out_of_range', lambda b: b.reference(R(80.0), 0.5)),
    ('stamp_from_future', lambda b: b.reference(*POSE, offset=1.0)),
    ('stamp_too_old', lambda b: b.reference(*POSE, offset=-2.0)),
    ('unstamped', lambda b: b.reference(*POSE, stamp=(0, 0))),
    ('out_of_order', lambda b: b.reference(*POSE, offset=-0.0025)),
]


def test_every_rejection_is_counted_by_reason_and_never_propagated():
    expected = {}
    with controller() as bench:
        bench.running()
        good = set()
        for reason, send in MEASUREMENT_CLASSES + REFERENCE_CLASSES:
            bench.clock.advance(0.001)
            bench.reference(*POSE)  # a valid pair between the bad ones
            bench.clock.advance(0.001)
            duty = bench.measure(*POSE)
            good.add((duty.sec, duty.nanosec))
            bench.clock.advance(0.001)
            before = len(bench.duties)
            assert send(bench) is None
            expected[reason] = expected.get(reason, 0) + 1
            assert bench.node.diagnostics.rejected == expected
            assert len(bench.duties) == before  # nothing published for a refused sample
        assert {(d.sec, d.nanosec) for d in bench.duties[-len(good):]} == good
        assert all(math.isfinite(d.first) and abs(d.first) <= 1 and abs(d.second) <= 1
                   for d in bench.duties)
        bench.ros.spin_until(lambda: len(bench.states) == len(bench.duties), what='every state')
        for state in bench.states:  # no bad value in any state either
            values = [state.reference_theta, state.reference_phi, state.measured_theta,
                      state.measured_phi, *state.duty, *state.p_term, *state.i_term, *state.error]
            assert all(math.isfinite(v) for v in values)
            # the gentle return's reference, from the first measured pose to the valid one
            assert state.mode == RUNNING and state.reference_theta == POSE[0]
            assert POSE[1] - R(0.5) <= state.reference_phi <= POSE[1]
        assert (bench.states[-1].reference_theta, bench.states[-1].reference_phi) == POSE
        want = {f'rejected_{k}': str(v) for k, v in expected.items()}
        want['rejected_total'] = str(sum(expected.values()))
        _, values = bench.diagnostic(lambda s, v: all(v.get(k) == n for k, n in want.items()),
                                     what='/diagnostics with every rejection counted')
        assert values['mode'] == 'running'
        assert int(values['received_measurements']) == len(good) + 1 + len(MEASUREMENT_CLASSES)


def test_a_second_measurement_publisher_closes_the_valves_then_clears_by_itself():
    with controller() as bench:
        bench.running()
        rogue = bench.probe.create_publisher(ElbowAngles, Topics.MEASURED_ANGLES,
                                             qos_profile_sensor_data)
        bench.ros.spin_until(lambda: len(publishers_on(bench.node, Topics.MEASURED_ANGLES)) == 2,
                             what='the rogue on the graph')
        bench.clock.advance(0.001)
        zero = bench.measure(*POSE, publisher=rogue)
        assert (zero.first, zero.second) == (0.0, 0.0) and bench.node.supervisor.mode == FAULT
        assert bench.node.diagnostics.rejected['second_source'] == 1
        bench.ros.spin_until(lambda: bench.states[-1].mode == FAULT, what='a FAULT state')
        bench.diagnostic(lambda s, v: '2 sources publish elbow_angles' in s.message)
        assert bench.node.diagnostics.level == ERROR
        assert bench.call('reset').success is False
        bench.probe.destroy_publisher(rogue)
        bench.ros.spin_until(lambda: len(publishers_on(bench.node, Topics.MEASURED_ANGLES)) == 1,
                             what='the rogue gone')
        bench.clock.advance(1.1)  # > SENSOR_CONFLICT_CLEAR_S since the rogue was heard
        conflict = bench.node.supervisor.measurements.conflict
        # where samples name no publisher (rclpy 7.1.6, Jazzy) only the graph tells when the
        # rogue left: the release counts from the first refresh that saw one publisher left
        bench.ros.spin_until(lambda: bench.node.supervisor.mode == WAITING
                             or conflict.alone_since is not None, what='a refresh after the rogue left')
        if bench.node.supervisor.mode != WAITING:
            assert bench.node.supervisor.mode == FAULT  # alone for less than 1 s: still latched
            bench.clock.advance(1.1)
        bench.ros.spin_until(lambda: bench.node.supervisor.mode == WAITING,
                             what='the conflict released at a diagnostics refresh')
        bench.reference(*POSE)
        bench.clock.advance(0.001)
        bench.measure(*POSE)
        assert bench.node.supervisor.mode == RUNNING


def test_a_second_reference_publisher_needs_a_reset_once_it_is_gone():
    with controller() as bench:
        bench.running()
        rogue = bench.probe.create_publisher(ElbowAngles, Topics.REFERENCE_ANGLES, 10)
        bench.ros.spin_until(lambda: len(publishers_on(bench.node, Topics.REFERENCE_ANGLES)) == 2,
                             what='the rogue on the graph')
        bench.clock.advance(0.001)
        bench.reference(*POSE, publisher=rogue)
        assert bench.node.diagnostics.rejected['second_source'] == 1
        assert bench.node.supervisor.mode == FAULT
        reply = bench.call('reset')
        assert not reply.success and '2 publishers on reference_angles' in reply.message
        bench.probe.destroy_publisher(rogue)
        bench.ros.spin_until(lambda: len(publishers_on(bench.node, Topics.REFERENCE_ANGLES)) == 1,
                             what='the rogue gone')
        reply = bench.call('reset')
        assert reply.success and reply.message == 'reference conflict cleared'
        assert bench.node.supervisor.mode == WAITING
        bench.ros.spin_until(lambda: bench.states[-1].mode == WAITING, what='a WAITING state')


# ------------------------------------------------------------------------ services
def test_emergency_stop_and_reset_services():
    with controller() as bench:
        bench.running()
        before = len(bench.duties)
        reply = bench.call('emergency_stop')
        assert reply.success and 'until ~/reset' in reply.message
        bench.ros.spin_until(lambda: len(bench.duties) > before, what='the e-stop zero')
        assert (bench.duties[before].first, bench.duties[before].second) == (0.0, 0.0)
        bench.ros.spin_until(lambda: bench.states[-1].mode == ESTOP, what='an ESTOP state')
        bench.clock.advance(0.001)
        assert bench.measure(*POSE)[3:] == (0.0, 0.0)
        bench.diagnostic(lambda s, v: 'emergency stop latched' in s.message)
        assert bench.node.diagnostics.level == ERROR
        reply = bench.call('reset')
        assert reply.success and reply.message == 'emergency stop cleared'
        bench.ros.spin_until(lambda: bench.states[-1].mode == WAITING, what='a WAITING state')
        bench.diagnostic(lambda s, v: 'emergency stop reset' in s.message)
        assert bench.node.diagnostics.level == WARN
        bench.reference(*POSE)
        bench.clock.advance(0.001)
        bench.measure(*POSE)
        assert bench.node.supervisor.mode == RUNNING
        assert bench.call('reset').message == 'nothing latched'


# ------------------------------------------------------------------------ decimation
def test_state_at_its_rate_and_at_every_mode_change():
    """At state_rate_hz the first cycle of each 1/rate interval of sample stamps is
    published, and every cycle that changes the mode."""
    with controller('state_rate_hz:=333.333333333') as bench:
        bench.reference(*POSE)
        for k in range(10):
            bench.clock.advance(0.001)
            bench.measure(*POSE)
        bench.call('emergency_stop')  # cycle 11: a mode change
        bench.ros.spin_until(lambda: len(bench.duties) == 11, what='the e-stop zero')
        duty_stamps = [(d.sec, d.nanosec) for d in bench.duties]
        buckets = [(sec * 10**9 + nanosec) // 3_000_000 for sec, nanosec in duty_stamps[:10]]
        picked = [i for i, b in enumerate(buckets) if i == 0 or b != buckets[i - 1]] + [10]
        bench.ros.spin_until(lambda: len(bench.states) == len(picked), what='the states')
        bench.ros.spin_for(20)
        assert [s.mode for s in bench.states] == [RUNNING] * (len(picked) - 1) + [ESTOP]
        stamps = [(s.header.stamp.sec, s.header.stamp.nanosec) for s in bench.states]
        assert stamps == [duty_stamps[i] for i in picked] and 4 <= len(picked) <= 5
        assert all(s.header.frame_id == 'elbow_base' for s in bench.states)


# ------------------------------------------------------------------------ parameters
def test_an_integer_for_a_float_parameter_is_taken():
    with controller() as bench:
        result = bench.set_parameter('kp', ParameterType.PARAMETER_INTEGER, integer_value=300)
        assert result.successful, result.reason
        value = bench.get_parameter('kp')
        assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 300.0
        assert all(pid.gains.kp == 300.0 for pid in bench.node.supervisor.law.pids)
        assert bench.node.params.changes == 1 and 'kp: 1500.0 -> 300.0' in bench.node.params.last_change


@pytest.mark.parametrize('name,value_type,value', [
    ('kp', ParameterType.PARAMETER_DOUBLE, {'double_value': -5.0}),
    ('kp', ParameterType.PARAMETER_DOUBLE, {'double_value': math.nan}),
    ('kp', ParameterType.PARAMETER_STRING, {'string_value': 'fast'}),
    ('antiwindup', ParameterType.PARAMETER_STRING, {'string_value': 'clamp'}),
    ('state_rate_hz', ParameterType.PARAMETER_DOUBLE, {'double_value': -1.0}),
    ('geometry_file', ParameterType.PARAMETER_STRING, {'string_value': '/tmp/other.yaml'}),
    ('qos_reliability', ParameterType.PARAMETER_STRING, {'string_value': 'reliable'}),
])
def test_refused_values_keep_the_old_value(name, value_type, value):
    with controller() as bench:
        old = bench.get_parameter(name)
        result = bench.set_parameter(name, value_type, **value)
        assert not result.successful and result.reason.strip()
        assert bench.get_parameter(name) == old
        assert bench.node.params.changes == 0


def test_a_safety_limit_may_be_tightened_but_not_loosened_at_run_time():
    with controller() as bench:
        result = bench.set_parameter('measurement_timeout_s', ParameterType.PARAMETER_DOUBLE,
                                     double_value=0.08)
        assert not result.successful and 'safety limit' in result.reason
        assert bench.node.params['measurement_timeout_s'] == 0.05
        result = bench.set_parameter('measurement_timeout_s', ParameterType.PARAMETER_DOUBLE,
                                     double_value=0.02)
        assert result.successful, result.reason
        assert bench.node.params['measurement_timeout_s'] == 0.02
        assert bench.node.watchdog_period_s == pytest.approx(0.004)  # followed by the watchdog
        bench.running()
        before = len(bench.duties)
        bench.clock.advance(0.025)  # past the new 20 ms, within the old 50 ms
        bench.ros.spin_until(lambda: len(bench.duties) > before, what="the watchdog's zero")
        assert bench.node.supervisor.mode == TIMEOUT
        assert not bench.set_parameter('measurement_timeout_s', ParameterType.PARAMETER_DOUBLE,
                                       double_value=0.05).successful


def test_gains_changed_at_run_time_reach_the_running_law():
    with controller() as bench:
        bench.running()
        integral = [s.integral for s in bench.node.supervisor.law.states]
        assert bench.set_parameter('ki', ParameterType.PARAMETER_DOUBLE, double_value=50000.0).successful
        assert all(p.gains.ki == 50000.0 for p in bench.node.supervisor.law.pids)
        assert [s.integral for s in bench.node.supervisor.law.states] == integral  # kept
        assert bench.node.supervisor.mode == RUNNING


# ------------------------------------------------------------------------ start-up
@pytest.mark.parametrize('args,words', [
    (['kpp:=5.0'], ['-p kpp:=5.0', 'controller_node has no parameter kpp', '(did you mean kp?)']),
    (['kp:=-5.0'], ['-p kp:=-5.0', 'outside its range']),
    (['antiwindup:=clamp'], ['antiwindup', "'clamp' is not one of"]),
    (['measurement_timeout_s:=0.5'], ['measurement_timeout_s', 'outside its range']),
])
def test_bad_start_up_overrides_are_refused_naming_them(args, words):
    argv = ['--ros-args'] + [x for a in args for x in ('-p', a)]
    with InProcess(argv) as ros:
        with pytest.raises(ConfigError) as info:
            ControllerNode(context=ros.context)
    for word in words:
        assert word in str(info.value), str(info.value)


def test_an_integer_start_up_value_for_a_float_is_taken():
    with InProcess(['--ros-args', '-p', 'kp:=300']) as ros:
        node = ros.add(ControllerNode(context=ros.context, clock=FakeClock()))
        assert node.params['kp'] == 300.0 and type(node.params['kp']) is float


BAD_GEOMETRIES = {
    'broken_geometry.yaml': (lambda path: path.write_text('platform_points: [[0, 0, 0]\nbase_points: :::\n'),
                             'not valid YAML'),
    # the Jacobian is singular inside the workspace: two poses share elongations
    'not_one_to_one.yaml': (lambda path: _write_geometry(path, base_points=[[0.025, 0.040, -0.030],
                                                                            [-0.025, 0.040, -0.030]]),
                            'not one-to-one'),
    # both rods through one base point on the axis: theta cannot be reached or told apart
    'unreachable.yaml': (lambda path: _write_geometry(path, rest_length=0.0,
                                                      base_points=[[0.0, 0.0, -0.08]] * 2),
                         'not one-to-one'),
}


def _write_geometry(path, **changes):
    import yaml
    path.write_text(yaml.safe_dump(dict(kinematics.Geometry.from_yaml().to_dict(), **changes)))


@pytest.mark.parametrize('name', sorted(BAD_GEOMETRIES))
def test_a_bad_geometry_file_is_refused_naming_it(tmp_path, name):
    write, words = BAD_GEOMETRIES[name]
    path = tmp_path / name
    write(path)
    with InProcess(['--ros-args', '-p', f'geometry_file:={path}']) as ros:
        with pytest.raises(ValueError) as info:
            ControllerNode(context=ros.context)
    assert name in str(info.value) and words in str(info.value)


def test_the_node_starts_waiting_with_valves_closed():
    with controller() as bench:
        status, values = bench.diagnostic(lambda s, v: True)
        assert status.message == 'valves closed: waiting for reference and measurement'
        assert bench.node.diagnostics.level == WARN
        assert values['mode'] == 'waiting' and values['rejected_total'] == '0'


def test_the_level_on_the_wire_is_the_nodes_level():
    with controller() as bench:
        status, _ = bench.diagnostic(lambda s, v: True)
        assert level_of(status.level) == WARN
