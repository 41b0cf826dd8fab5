"""elbow_fk.joint_state against the kinematics, and the JointState it builds against the
elbow_angles samples it comes from (here, not in elbow_fk/test: elbow_fk is another's)."""

import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from elbow_common.names import BASE_FRAME, JOINT_NAMES
from elbow_common.stamps import Decimator, split_ns
from elbow_common.wire import Encoder, decode
from elbow_fk import kinematics
from elbow_fk.joint_state import (JOINT_STATE_NAMES, MOUNT_JOINTS, PISTON_JOINTS, JointPositions,
                                  JointStateBuilder, piston_mounts)
from urdf_chain import rot_x, rot_y

GEOMETRY = kinematics.Geometry.from_yaml()


def random_poses(n=200, seed=3):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(*GEOMETRY.theta_limits, n), rng.uniform(*GEOMETRY.phi_limits, n)])


def test_the_names_are_the_pose_joints_first_then_the_pistons():
    assert JOINT_STATE_NAMES[:2] == JOINT_NAMES
    assert JOINT_STATE_NAMES[2:4] == PISTON_JOINTS
    assert JOINT_STATE_NAMES[4:] == MOUNT_JOINTS[0] + MOUNT_JOINTS[1]
    assert len(set(JOINT_STATE_NAMES)) == 8


def test_the_positions_are_the_pose_the_elongations_and_angles_pointing_each_cylinder_along_its_link():
    positions_of = JointPositions(GEOMETRY)
    mounts = piston_mounts(GEOMETRY)
    for theta, phi in random_poses():
        positions = positions_of(float(theta), float(phi))
        assert positions[:2] == (theta, phi)
        np.testing.assert_allclose(positions[2:4], kinematics.inverse_kinematics(GEOMETRY, theta, phi),
                                   rtol=0, atol=1e-15)
        links = kinematics.rotation(theta, phi) @ GEOMETRY.platform_points.T - GEOMETRY.base_points.T
        for i, mount in enumerate(mounts):
            alpha, beta = positions[4 + 2 * i: 6 + 2 * i]
            frame = rot_y(mount.pitch) @ rot_x(mount.roll)            # URDF rpy (roll, pitch, 0)
            axis = frame @ rot_x(alpha) @ rot_y(beta) @ [0.0, 0.0, 1.0]
            link = links[:, i]
            np.testing.assert_allclose(axis, link / np.linalg.norm(link), atol=1e-13)


def test_the_mount_frames_are_at_the_base_points_with_the_rotation_they_state():
    for mount, b in zip(piston_mounts(GEOMETRY), GEOMETRY.base_points):
        assert mount.base_point == tuple(b)
        np.testing.assert_allclose(mount.rotation, rot_y(mount.pitch) @ rot_x(mount.roll), atol=1e-15)


def test_the_mount_angles_stay_far_from_the_universal_joint_s_singularity():
    positions_of = JointPositions(GEOMETRY)
    grid = kinematics.workspace_grid(GEOMETRY)
    angles = np.array([positions_of(float(t), float(p))[4:] for t, p in grid])
    assert np.degrees(np.abs(angles).max()) < 60.0  # the singularity is at 90 deg


def test_the_joint_state_carries_each_elbow_angles_sample_it_is_built_from():
    """fk_node's wiring: elbow_angles at 1 kHz, joint_states at 100 Hz (Decimator by stamp).
    Every JointState has the stamp and (theta, phi) of the elbow_angles sample of that stamp,
    bit for bit, and one goes out per 10 ms of stamps."""
    builder = JointStateBuilder(GEOMETRY)
    msg = builder.message()
    due = Decimator(100.0)
    angles_encoder = Encoder(BASE_FRAME)
    start_ns = 1_700_000_000_123_456_789
    poses = random_poses(500)
    published = []
    for k, (theta, phi) in enumerate(poses):
        sec, nanosec = split_ns(start_ns + k * 1_000_000)
        sample = decode(angles_encoder.encode(sec, nanosec, float(theta), float(phi)))  # elbow_angles
        if due.due(sample.sec, sample.nanosec):
            builder.fill(msg, sample.sec, sample.nanosec, sample.first, sample.second)
            published.append((sample, deserialize_message(serialize_message(msg), JointState)))
    assert len(published) == 51  # stamps .123 to .622 s: the 10 ms intervals 12 to 62
    for sample, state in published:
        assert (state.header.stamp.sec, state.header.stamp.nanosec) == (sample.sec, sample.nanosec)
        assert state.header.frame_id == BASE_FRAME == sample.frame_id
        assert tuple(state.name) == JOINT_STATE_NAMES
        assert (state.position[0], state.position[1]) == (sample.first, sample.second)
        assert list(state.position) == list(builder.positions(sample.first, sample.second))
        assert len(state.velocity) == 0 and len(state.effort) == 0  # not measured: not invented


def test_the_encoded_bytes_deserialize_to_the_filled_message():
    builder = JointStateBuilder(GEOMETRY)
    msg = builder.message()
    for k, (theta, phi) in enumerate(random_poses(20)):
        sec, nanosec = 1_700_000_000 + k, 999_999_999 - k
        builder.fill(msg, sec, nanosec, float(theta), float(phi))
        decoded = deserialize_message(builder.encode(sec, nanosec, float(theta), float(phi)), JointState)
        assert decoded == msg


def test_another_frame_id_changes_only_the_frame():
    msg = deserialize_message(JointStateBuilder(GEOMETRY, 'a_longer_frame_name').encode(5, 6, 0.1, 0.2),
                              JointState)
    assert msg.header.frame_id == 'a_longer_frame_name'
    assert list(msg.position[:2]) == [0.1, 0.2] and tuple(msg.name) == JOINT_STATE_NAMES


def test_a_pose_at_the_workspace_corners_is_finite():
    positions_of = JointPositions(GEOMETRY)
    for theta in GEOMETRY.theta_limits:
        for phi in GEOMETRY.phi_limits:
            assert all(math.isfinite(v) for v in positions_of(theta, phi))


@pytest.mark.parametrize('theta, phi', [(math.nan, 0.5), (0.1, math.inf)])
def test_a_non_finite_pose_is_refused_not_passed_on(theta, phi):
    builder = JointStateBuilder(GEOMETRY)
    with pytest.raises(ValueError, match='non-finite pose'):
        builder.positions(theta, phi)
    with pytest.raises(ValueError, match='non-finite pose'):
        builder.encode(1, 2, theta, phi)
