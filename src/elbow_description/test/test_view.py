"""ArmView, the visualizer's core: which poses are drawn, with which duty, and what is refused."""

import math
import struct

import pytest
from rclpy.serialization import serialize_message

from elbow_common.names import PHI_JOINT, THETA_JOINT
from elbow_common.stamps import split_ns
from elbow_description.scene import duty_colour
from elbow_description.view import ArmView, cdr_stamp
from elbow_fk import kinematics
from elbow_fk.joint_state import JOINT_STATE_NAMES, JointStateBuilder

GEOMETRY = kinematics.Geometry.from_yaml()
T0 = 1_700_000_000
NAMES = list(JOINT_STATE_NAMES)
POSE = [0.3, 0.8] + [0.0] * 6


def view(rate_hz=30.0, max_age_s=0.1):
    return ArmView(GEOMETRY, rate_hz, max_age_s)


def pistons(parts):
    return [p for p in parts if p.name.startswith('piston')]


def test_the_stamp_is_read_from_the_bytes_of_any_stamped_message():
    msg = JointStateBuilder(GEOMETRY).message()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 123, 456789
    assert cdr_stamp(serialize_message(msg)) == (123, 456789)
    assert cdr_stamp(b'\x00\x00\x00\x00' + struct.pack('>iI', 7, 8) + b'\x00' * 8) == (7, 8)  # big endian
    assert cdr_stamp(b'\x00\x01\x00\x00\x01') is None
    assert cdr_stamp(b'\x07\x01\x00\x00' + b'\x00' * 12) is None


def test_the_first_pose_of_each_marker_interval_is_drawn():
    v = view(30.0)
    stamps = [T0 * 10**9 + 5_000_000 + k * 1_000_000 for k in range(1000)]  # 1 s at 1 kHz
    due = [k for k, t in enumerate(stamps) if v.due(*split_ns(t))]
    interval = round(1e9 / 30.0)
    first_of_each = [k for k, t in enumerate(stamps) if k == 0 or t // interval != stamps[k - 1] // interval]
    assert due == first_of_each and len(due) in (30, 31)


def test_rate_zero_draws_every_pose_and_a_rate_change_takes_effect():
    v = view(0.0)
    assert all(v.due(T0, k * 1000) for k in range(10))
    v.set_rate(10.0)
    assert [v.due(T0, k * 50_000_000) for k in range(4)] == [True, False, True, False]


def test_a_recent_duty_colours_the_pistons_and_an_old_one_does_not():
    v = view(max_age_s=0.1)
    assert v.on_duty(T0, 0, 0.5, -1.0) is None
    parts = v.draw(T0, 50_000_000, NAMES, POSE)
    assert [p.colour for p in pistons(parts)] == [duty_colour(0.5), duty_colour(-1.0)]
    parts = v.draw(T0, 200_000_000, NAMES, POSE)  # 0.2 s after the duty's stamp
    assert [p.colour for p in pistons(parts)] == [duty_colour(None)] * 2


def test_no_duty_yet_draws_the_pistons_as_unknown():
    assert [p.colour for p in pistons(view().draw(T0, 0, NAMES, POSE))] == [duty_colour(None)] * 2


@pytest.mark.parametrize('f1, f2', [(1.2, 0.0), (0.0, math.nan), (-math.inf, 0.0)])
def test_a_bad_duty_is_refused_and_the_previous_one_kept(f1, f2):
    v = view()
    v.on_duty(T0, 0, 0.25, 0.0)
    assert v.on_duty(T0, 1000, f1, f2) == 'bad_duty'
    assert v.duty == (0.25, 0.0)


def test_the_pose_is_found_by_joint_name_among_other_joints():
    v = view()
    names = ['some_gripper_joint', PHI_JOINT, 'another_joint', THETA_JOINT]
    parts = v.draw(T0, 0, names, [9.0, 0.8, -9.0, 0.3])
    assert parts == v.draw(T0, 0, NAMES, POSE)


@pytest.mark.parametrize('names, positions, reason', [
    (['a_joint', PHI_JOINT], [0.1, 0.2], 'no_pose_joints'),
    (NAMES, POSE[:1], 'malformed'),
    (NAMES, [math.nan] + POSE[1:], 'non_finite'),
    (NAMES, [0.1, math.inf] + POSE[2:], 'non_finite'),
])
def test_a_joint_state_without_a_usable_pose_is_refused(names, positions, reason):
    assert view().draw(T0, 0, names, positions) == reason


def test_a_bad_stamp_is_refused():
    assert view().draw(0, 0, NAMES, POSE) == 'unstamped'
    assert view().on_duty(T0, 10**9, 0.0, 0.0) == 'invalid_stamp'


def test_a_new_set_of_names_is_looked_up_again():
    v = view()
    assert v.draw(T0, 0, ['x'], [0.0]) == 'no_pose_joints'
    assert not isinstance(v.draw(T0, 0, NAMES, POSE), str)
    assert v.draw(T0, 0, ['x'], [0.0]) == 'no_pose_joints'


def test_a_joint_state_from_the_builder_is_drawn_at_its_pose():
    builder = JointStateBuilder(GEOMETRY)
    msg = builder.fill(builder.message(), T0, 0, 0.3, 0.8)
    assert view().draw(T0, 0, msg.name, msg.position) == view().draw(T0, 0, NAMES, POSE)
