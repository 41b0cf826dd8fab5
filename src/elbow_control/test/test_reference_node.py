"""reference_node in-process: the references it publishes (stamp, frame, values along the
profile), ~/start, profile changes, and joint trajectories on ~/joint_trajectory (accepted,
followed, held, replaced; every refusal class counted, and never moving the reference).
The node runs on a FakeClock: its stamps and profile times are the test's, so the values
are exact whatever the machine's load."""

from __future__ import annotations

import math
import signal
from contextlib import contextmanager

import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from elbow_msgs.msg import ElbowAngles, Topics
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from elbow_common.clock import FakeClock
from elbow_common.names import JOINT_NAMES, PHI_JOINT, THETA_JOINT
from elbow_common.params import ConfigError
from elbow_common.stamps import split_ns
from elbow_common.testing import InProcess
from elbow_common.wire import decode
from elbow_control import references
from elbow_control.reference_node import ReferenceNode, parse_start_message

R = math.radians
NAME = 'reference_node'


class Bench:
    def __init__(self, ros: InProcess, node: ReferenceNode, clock: FakeClock):
        self.ros, self.node, self.clock = ros, node, clock
        self.probe = ros.probe()
        self.samples = []
        self.diagnostics = []
        self.probe.create_subscription(ElbowAngles, Topics.REFERENCE_ANGLES,
                                       lambda data: self.samples.append(decode(data)), 10, raw=True)
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.diagnostics.extend(
            s for s in m.status if s.name == NAME), 100)
        self.trajectories = self.probe.create_publisher(JointTrajectory,
                                                        f'/{NAME}/joint_trajectory', 10)
        ros.spin_until(lambda: self.trajectories.get_subscription_count()
                       and node.count_subscribers(Topics.REFERENCE_ANGLES), what='discovery')

    def now(self):
        return split_ns(round(self.clock.stamp_now() * 1e9))

    def sample(self):
        """The next reference published at the clock's now: (theta, phi)."""
        stamp = self.now()
        start = len(self.samples)
        found = self.ros.spin_until(lambda: next((s for s in self.samples[start:]
                                                  if (s.sec, s.nanosec) == stamp), None),
                                    what=f'a reference stamped {stamp}')
        assert found.frame_id == 'elbow_base'
        return found.first, found.second

    def at(self, t_s):
        """Move the clock to ``t_s`` after the start of the bench, then sample."""
        self.clock.advance(self.t0 + t_s - self.clock.stamp_now())
        return self.sample()

    def send(self, msg: JointTrajectory) -> str | None:
        """Publish a trajectory; None if accepted, else the reason it was refused."""
        accepted, refused = self.node.trajectories_accepted, sum(self.node.diagnostics.rejected.values())
        self.trajectories.publish(msg)
        self.ros.spin_until(lambda: self.node.trajectories_accepted > accepted or sum(
            self.node.diagnostics.rejected.values()) > refused, what='the trajectory handled')
        if self.node.trajectories_accepted > accepted:
            return None
        return self.node.last_trajectory_refusal.split(':', 1)[0]

    def call(self, service):
        return self.ros.call(self.probe, Trigger, f'/{NAME}/{service}', Trigger.Request())

    def set_parameter(self, name, value_type, **value):
        request = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
            type=value_type, **value))])
        return self.ros.call(self.probe, SetParameters, f'/{NAME}/set_parameters', request).results[0]

    def diagnostic(self, condition, what='a /diagnostics status'):
        start = len(self.diagnostics)

        def found():
            for status in self.diagnostics[start:]:
                values = {kv.key: kv.value for kv in status.values}
                if condition(status, values):
                    return status, values
            return None
        return self.ros.spin_until(found, what=what)


@contextmanager
def reference_node(*params):
    args = ['--ros-args', '-p', 'diagnostics_period_s:=0.05']
    for p in params:
        args += ['-p', p]
    with InProcess(args) as ros:
        clock = FakeClock()
        node = ros.add(ReferenceNode(context=ros.context, clock=clock))
        bench = Bench(ros, node, clock)
        bench.t0 = clock.stamp_now()
        yield bench


def trajectory(points, names=JOINT_NAMES, stamp=(0, 0)):
    """points: (theta, phi, t[, velocities]) in JOINT_NAMES order, reordered to ``names``."""
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    msg.header.frame_id = ''
    for point in points:
        theta, phi, t = point[:3]
        by_name = {THETA_JOINT: theta, PHI_JOINT: phi}
        p = JointTrajectoryPoint(positions=[by_name.get(n, 0.0) for n in names])
        if len(point) > 3:
            vel = {THETA_JOINT: point[3][0], PHI_JOINT: point[3][1]}
            p.velocities = [vel.get(n, 0.0) for n in names]
        sec = math.floor(t)
        p.time_from_start = Duration(sec=sec, nanosec=round((t - sec) * 1e9))
        msg.points.append(p)
    return msg


CONSTANT = (0.0, R(45.0))  # the constant profile's shipped value


# ------------------------------------------------------------------------ the profile
def test_the_profile_on_request_waits_at_t0_then_runs_from_the_start_stamp():
    with reference_node('start:=on_request') as bench:
        first = references.paper_trapezoids()(0.0)
        assert bench.sample() == first
        assert bench.at(3.0) == first  # not started: the t = 0 value
        reply = bench.call('start')
        assert reply.success and parse_start_message(reply.message) == pytest.approx(
            bench.clock.stamp_now(), abs=1e-9)
        t_start = bench.clock.stamp_now() - bench.t0
        halfway = bench.at(t_start + 1.75)
        assert halfway == pytest.approx((R(20.0), R(40.0)))  # the trapezoids' halfway up


def test_the_profile_starts_when_its_first_subscriber_is_there():
    with reference_node() as bench:  # start: on_subscriber (the shipped value)
        assert bench.sample() == references.paper_trapezoids()(0.0)  # a subscriber: started
        assert bench.at(1.75) == pytest.approx((R(20.0), R(40.0)))


def test_a_profile_change_is_validated_then_starts_from_t0():
    with reference_node('profile:=constant') as bench:
        assert bench.sample() == pytest.approx(CONSTANT)
        result = bench.set_parameter('constant_phi_rad', ParameterType.PARAMETER_DOUBLE,
                                     double_value=2.0)  # 115 deg: outside the joint range
        assert not result.successful and 'outside the joint range' in result.reason
        assert bench.at(0.1) == pytest.approx(CONSTANT)
        assert bench.set_parameter('constant_phi_rad', ParameterType.PARAMETER_DOUBLE,
                                   double_value=0.5).successful
        assert bench.at(0.2) == pytest.approx((0.0, 0.5))


# ------------------------------------------------------------------------ trajectories
def test_a_trajectory_is_followed_from_the_reference_then_held_until_start():
    with reference_node('profile:=constant') as bench:
        assert bench.sample() == pytest.approx(CONSTANT)
        names = (PHI_JOINT, THETA_JOINT)  # any order
        assert bench.send(trajectory([(0.2, R(50.0), 1.0), (0.3, R(50.0), 2.0)], names)) is None
        t = bench.clock.stamp_now() - bench.t0  # received now: stamp 0 = start on receipt
        assert bench.at(t + 0.5) == pytest.approx((0.1, R(47.5)))  # the join from (0, 45 deg)
        assert bench.at(t + 1.5) == pytest.approx((0.25, R(50.0)))
        _, values = bench.diagnostic(lambda s, v: v['source'] == 'trajectory')
        assert values['trajectories_accepted'] == '1'
        assert bench.at(t + 10.0) == pytest.approx((0.3, R(50.0)))  # its last point, held
        bench.diagnostic(lambda s, v: v['source'] == 'trajectory done: holding its last point')
        assert bench.call('start').success  # only ~/start brings the profile back
        assert bench.at(t + 10.1) == pytest.approx(CONSTANT)
        bench.diagnostic(lambda s, v: v['source'] == 'profile')


def test_cubic_hermite_points_are_met():
    with reference_node('profile:=constant') as bench:
        points = [(0.1, R(46.0), 1.0, (0.1, 0.0)), (0.3, R(48.0), 2.0, (0.0, 0.0))]
        assert bench.send(trajectory(points)) is None
        t = bench.clock.stamp_now() - bench.t0
        assert bench.at(t + 1.0) == pytest.approx((0.1, R(46.0)), abs=1e-12)
        assert bench.at(t + 2.0) == pytest.approx((0.3, R(48.0)), abs=1e-12)


def test_a_future_stamp_keeps_the_profile_until_then_and_a_newer_trajectory_takes_over():
    with reference_node('profile:=constant') as bench:
        start = bench.clock.stamp_now() + 1.0
        assert bench.send(trajectory([(0.2, R(45.0), 1.0)], stamp=split_ns(round(start * 1e9)))) is None
        assert bench.at(0.5) == pytest.approx(CONSTANT)
        bench.diagnostic(lambda s, v: v['source'] == 'profile (trajectory pending)')
        assert bench.at(1.5) == pytest.approx((0.1, R(45.0)))
        # a second one, now: it joins from where the first one is and replaces it
        assert bench.send(trajectory([(0.1, R(50.0), 1.0)])) is None
        assert bench.at(2.0) == pytest.approx((0.1, R(47.5)))
        assert bench.at(5.0) == pytest.approx((0.1, R(50.0)))


BAD = [  # (reason, message): every refusal class of elbow_control.trajectory
    ('trajectory_unknown_joint', trajectory([(0.1, 0.8, 1.0)], names=(THETA_JOINT, 'elbow_joint'))),
    ('trajectory_joint_names', trajectory([(0.1, 0.8, 1.0)], names=(THETA_JOINT,))),
    ('trajectory_empty', trajectory([])),
    ('trajectory_malformed', trajectory([(0.1, R(45.0), 1.0, (0.0, 0.0)), (0.1, R(45.0), 2.0)])),
    ('trajectory_non_finite', trajectory([(math.nan, R(45.0), 1.0)])),
    ('trajectory_non_finite', trajectory([(0.0, R(45.0), 1.0, (math.inf, 0.0))])),
    ('trajectory_time_not_increasing', trajectory([(0.0, R(45.0), 2.0), (0.1, R(45.0), 1.0)])),
    ('trajectory_out_of_range', trajectory([(0.0, R(95.0), 50.0)])),
    ('trajectory_too_fast', trajectory([(0.0, R(45.0), 1.0), (0.0, R(85.0), 1.5)])),
    ('trajectory_too_fast', trajectory([(0.0, R(45.0), 1.0, (0.0, 0.9))])),
    ('trajectory_start_in_past', trajectory([(0.0, R(50.0), 1.0)], stamp=(999_999, 0))),
]


def test_every_refused_trajectory_is_counted_and_never_moves_the_reference():
    with reference_node('profile:=constant') as bench:
        expected = {}
        for k, (reason, msg) in enumerate(BAD):
            assert bench.send(msg) == reason, (reason, bench.node.last_trajectory_refusal)
            expected[reason] = expected.get(reason, 0) + 1
            assert bench.at(0.01 * (k + 1)) == pytest.approx(CONSTANT)  # unmoved
        assert bench.node.trajectories_accepted == 0
        assert dict(bench.node.diagnostics.rejected) == expected
        want = {f'rejected_{k}': str(v) for k, v in expected.items()}
        _, values = bench.diagnostic(lambda s, v: all(v.get(k) == n for k, n in want.items()),
                                     what='/diagnostics with every refusal counted')
        assert values['source'] == 'profile' and values['last_trajectory_refusal'].startswith(
            'trajectory_start_in_past: header.stamp is')
        assert bench.at(5.0) == pytest.approx(CONSTANT)


def test_the_speed_limit_is_a_safety_limit():
    with reference_node('profile:=constant') as bench:
        msg = trajectory([(0.0, R(45.0) + 0.6, 1.0)])  # 0.6 rad/s on the join
        tighten = bench.set_parameter('trajectory_max_joint_speed_rad_s',
                                      ParameterType.PARAMETER_DOUBLE, double_value=0.5)
        assert tighten.successful
        assert bench.send(msg) == 'trajectory_too_fast'
        loosen = bench.set_parameter('trajectory_max_joint_speed_rad_s',
                                     ParameterType.PARAMETER_DOUBLE, double_value=0.7)
        assert not loosen.successful and 'safety limit' in loosen.reason
        assert bench.node.params['trajectory_max_joint_speed_rad_s'] == 0.5


# ------------------------------------------------------------------------ start-up
BAD_CSV = 't_s,theta_rad,phi_rad\n0,0,0.5\n1,abc,0.6\n'


def _csv(tmp_path, text=BAD_CSV):
    path = tmp_path / 'waypoints_bad.csv'
    path.write_text(text)
    return path


@pytest.mark.parametrize('make_args,words', [
    (lambda tmp: ['profile:=csv', f'csv_file:={_csv(tmp)}'],
     ['waypoints_bad.csv:3', 'theta_rad', 'not a number']),
    (lambda tmp: ['profile:=csv', f'csv_file:={tmp / "nowhere.csv"}'], ['nowhere.csv', 'cannot read']),
    (lambda tmp: ['profile:=constant', 'constant_phi_rad:=2.0'], ['outside the joint range']),
    (lambda tmp: ['profil:=sine'], ['-p profil:=sine', 'did you mean profile?']),
    (lambda tmp: ['trajectory_max_joint_speed_rad_s:=5.0'], ['outside its range']),
])
def test_bad_start_up_configuration_is_refused_with_one_clear_message(tmp_path, make_args, words):
    args = ['--ros-args'] + [x for a in make_args(tmp_path) for x in ('-p', a)]
    with InProcess(args) as ros:
        with pytest.raises(ConfigError) as info:
            ReferenceNode(context=ros.context)
    for word in words:
        assert word in str(info.value), str(info.value)


def test_the_process_exits_with_one_line_on_a_bad_csv(tmp_path, capsys):
    """The whole start-up path of ``reference_node`` (elbow_common.node_main.run), in this
    process: status 2, one line naming the node, the file and line, no traceback."""
    from elbow_control import reference_node as module

    path = _csv(tmp_path)
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with pytest.raises(SystemExit) as status:
            module.main(['reference_node', '--ros-args', '-p', 'profile:=csv',
                         '-p', f'csv_file:={path}'])
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    assert status.value.code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and 'Traceback' not in err[0]
    assert err[0].startswith('reference_node: error: ') and f'{path}:3' in err[0]
