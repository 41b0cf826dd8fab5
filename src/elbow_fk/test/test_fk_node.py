"""fk_node in-process: samples in, poses out, bad samples counted by reason and never
published. Spun once per message; the assertions are on what arrived, never on when (a
sample a loaded host delivers past max_stamp_age_s is refused as too old, so valid and bad
samples alike are re-sent, fresh, until the node has shown what it did with them)."""

from __future__ import annotations

import math

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from elbow_msgs.msg import ElbowAngles, PistonLengths, Topics
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data

from elbow_common.params import defaults
from elbow_common.status import ERROR, OK, level_of
from elbow_common.testing import InProcess
from elbow_common.wire import Encoder
from elbow_fk import kinematics
from elbow_fk.fk_node import FkNode
from elbow_fk.fk_solver import fk_params

GEOM = kinematics.Geometry.from_yaml()
DEG = math.pi / 180.0
FAST_DIAGNOSTICS = ['--ros-args', '-p', 'diagnostics_period_s:=0.05']
ENCODER = Encoder('elbow_base')
#: the issue's example: lengths no pose produces, which the old node published as a pose
UNREACHABLE = (-5.22e-3, 39.87e-3)


class Harness:
    """The test's side of one fk_node: a piston-length publisher, the poses it publishes and
    the latest /diagnostics status of fk_node."""

    def __init__(self, ros: InProcess, node: FkNode):
        self.ros, self.node = ros, node
        probe = ros.probe()
        self.poses: list[ElbowAngles] = []
        self.status = None
        self.statuses = 0
        probe.create_subscription(ElbowAngles, Topics.MEASURED_ANGLES, self.poses.append,
                                  qos_profile_sensor_data)
        probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.pub = probe.create_publisher(PistonLengths, Topics.PISTON_LENGTHS, qos_profile_sensor_data)
        ros.spin_until(lambda: self.pub.get_subscription_count() and node.count_subscribers(
            Topics.MEASURED_ANGLES) >= 1 and self.status is not None, 'discovery')
        self.sent: set[tuple[int, int]] = set()

    def _on_diagnostics(self, msg: DiagnosticArray):
        for status in msg.status:
            if status.name == 'fk_node':
                self.status = status
                self.statuses += 1

    def values(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.status.values}

    def count(self, reason: str) -> int:
        return int(self.values().get(f'rejected_{reason}', 0))

    def send(self, l1: float, l2: float, stamp_ns: int | None = None, raw: bytes | None = None):
        """Publish one sample, stamped now (the node's clock) unless ``stamp_ns`` is given."""
        sec, nanosec = divmod(self.node.clock.stamp_now_ns() if stamp_ns is None else stamp_ns, 10**9)
        self.sent.add((sec, nanosec))
        self.pub.publish(raw if raw is not None else ENCODER.encode(sec, nanosec, l1, l2))
        return sec, nanosec

    def send_until(self, make, condition, what: str, attempts: int = 400):
        """``make()`` publishes a sample; repeat (spinning in between) until ``condition()``."""
        for _ in range(attempts):
            if condition():
                return
            make()
            for _ in range(20):
                self.ros.spin_once(0.01)
                if condition():
                    return
        raise AssertionError(f'{what} never happened ({attempts} samples)')


@pytest.fixture
def fk():
    with InProcess(FAST_DIAGNOSTICS) as ros:
        node = ros.add(FkNode(context=ros.context))
        yield Harness(ros, node)


def test_a_sample_becomes_the_pose_with_the_same_stamp(fk):
    l1, l2 = kinematics.inverse_kinematics_single(GEOM, 0.3, 0.8)
    stamps = []
    fk.send_until(lambda: stamps.append(fk.send(l1, l2)), lambda: fk.poses, 'a pose')
    out = fk.poses[0]
    assert (out.header.stamp.sec, out.header.stamp.nanosec) in stamps
    assert out.header.frame_id == 'elbow_base'
    assert math.isclose(out.theta, 0.3, abs_tol=1e-6) and math.isclose(out.phi, 0.8, abs_tol=1e-6)


def test_a_bare_node_runs_on_the_declared_defaults(fk):
    """One default: what a bare ``ros2 run elbow_fk fk_node`` runs on is fk_params()."""
    shipped = defaults(fk_params())
    for name, value in shipped.items():
        assert fk.node.get_parameter(name).value == value, name
    values = fk.values()
    assert values['refinement_steps'] == '1' and values['ik_tolerance_m'] == '2e-05'
    assert values['model'] == 'fk_cascade30_zscore.onnx'
    assert float(values['self_test_grid_max_error_deg']) == pytest.approx(0.229, abs=5e-4)
    assert float(values['self_test_solver_max_error_deg']) < 0.002
    assert level_of(fk.status.level) == OK


def test_a_sensor_stuck_at_an_unreachable_pair_publishes_nothing_and_says_why(fk):
    """The fk_node half of the closed-loop case: nothing reaches the controller (whose
    measurement timeout then closes the valves) and /diagnostics names the reason."""
    need = 20
    fk.send_until(lambda: fk.send(*UNREACHABLE), lambda: fk.count('outside_workspace') >= need,
                  f'{need} refusals counted')
    assert fk.poses == []
    assert level_of(fk.status.level) == ERROR
    assert fk.status.message == 'dropping piston lengths: outside workspace'
    assert fk.count('total') == fk.count('outside_workspace') + fk.count('stamp_too_old')
    # the sensor recovers: poses again, and the status clears
    l1, l2 = kinematics.inverse_kinematics_single(GEOM, 0.1, 0.4)
    fk.send_until(lambda: fk.send(l1, l2), lambda: fk.poses and level_of(fk.status.level) == OK, 'recovery')


@pytest.mark.parametrize('kind, reason, sample', [
    ('NaN l1', 'non_finite', lambda ok, now: (math.nan, ok[1], now)),
    ('+Inf l2', 'non_finite', lambda ok, now: (ok[0], math.inf, now)),
    ('-Inf l1', 'non_finite', lambda ok, now: (-math.inf, ok[1], now)),
    ('mm, not m (63.6)', 'outside_workspace', lambda ok, now: (63.6, 63.6, now)),
    ('-5 cm', 'outside_workspace', lambda ok, now: (-0.05, ok[1], now)),
    ('0.5 mm beyond the phi = 0 edge', 'outside_workspace',
     lambda ok, now: (*kinematics.inverse_kinematics_single(GEOM, 0.0, -2 * DEG), now)),
    ('stamp +1 s', 'stamp_from_future', lambda ok, now: (*ok, now + 10**9)),
    ('stamp -1 s', 'stamp_too_old', lambda ok, now: (*ok, now - 10**9)),
    ('stamp 0', 'unstamped', lambda ok, now: (*ok, 0)),
])
def test_bad_piston_lengths_are_counted_by_reason_and_never_published(fk, kind, reason, sample):
    ok = kinematics.inverse_kinematics_single(GEOM, 10 * DEG, 40 * DEG)
    fk.send_until(lambda: fk.send(*ok), lambda: fk.poses, 'a pose first')
    bad = set()

    def send_bad():
        l1, l2, stamp_ns = sample(ok, fk.node.clock.stamp_now_ns())
        bad.add(fk.send(l1, l2, stamp_ns))

    need = 5
    fk.send_until(send_bad, lambda: fk.count(reason) >= need, f'{need} x {reason}')
    assert fk.status.message.startswith('dropping piston lengths'), fk.status.message
    others = {k: v for k, v in fk.values().items() if k.startswith('rejected_')
              and k not in (f'rejected_{reason}', 'rejected_total', 'rejected_stamp_too_old')}
    assert all(v == '0' for v in others.values()), others
    for out in fk.poses:  # never propagated: every output finite, in range, from a good sample
        assert math.isfinite(out.theta) and math.isfinite(out.phi)
        assert GEOM.in_workspace(out.theta, out.phi, 0.0087)
        assert (out.header.stamp.sec, out.header.stamp.nanosec) not in bad
    before = len(fk.poses)
    fk.send_until(lambda: fk.send(*ok), lambda: len(fk.poses) > before, 'still answering')


def test_out_of_order_and_malformed_samples(fk):
    ok = kinematics.inverse_kinematics_single(GEOM, -20 * DEG, 70 * DEG)
    fk.send_until(lambda: fk.send(*ok), lambda: fk.poses, 'a pose first')
    repeated = []

    def valid_then_its_stamp_again():
        before = len(fk.poses)
        fk.send_until(lambda: fk.send(*ok), lambda: len(fk.poses) > before, 'a fresh pose')
        last = fk.poses[-1].header.stamp  # the last accepted sample's stamp, sent again
        repeated.append(fk.send(*ok, stamp_ns=last.sec * 10**9 + last.nanosec))

    fk.send_until(valid_then_its_stamp_again, lambda: fk.count('out_of_order') >= 3,
                  'out of order counted')
    stamps = [(p.header.stamp.sec, p.header.stamp.nanosec) for p in fk.poses]
    assert len(stamps) == len(set(stamps))  # no stamp published twice
    fk.send_until(lambda: fk.send(0, 0, raw=b'\x00\x01\x00\x00garbage'),
                  lambda: fk.count('malformed') >= 3, 'malformed counted')


def test_tightened_ik_tolerance_applies_at_once_and_cannot_be_loosened(fk):
    # a pose 0.01 deg past the widened phi = 0 limit: ~5 um outside the reachable set
    just_out = kinematics.inverse_kinematics_single(GEOM, 0.0, -0.0087 - 0.01 * DEG)
    fk.send_until(lambda: fk.send(*just_out), lambda: fk.poses, 'published at 20 um')
    result = fk.node.set_parameters([Parameter('ik_tolerance_m', value=1e-6)])[0]
    assert result.successful
    fk.send_until(lambda: fk.send(*just_out), lambda: fk.count('outside_workspace') >= 3,
                  'refused at 1 um')
    result = fk.node.set_parameters([Parameter('ik_tolerance_m', value=2e-5)])[0]
    assert not result.successful and 'safety limit' in result.reason
    result = fk.node.set_parameters([Parameter('refinement_steps', value=2)])[0]
    assert not result.successful and 'read-only' in result.reason
