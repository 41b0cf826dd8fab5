"""Every joint of the elbow's URDF for one pose, and the sensor_msgs/JointState that carries it.

The mechanism is a closed chain; its URDF (elbow_description) is the tree ROS tools can
draw: from the base, ``elbow_flexion_joint`` (phi, about x) and ``forearm_pronation_joint``
(theta, about z) carry the forearm platform (R = Rx(phi) Rz(theta), paper Eq. 1); and per
piston a universal joint at B_i (``pistonN_mount_x_joint`` about the mount frame's x, then
``pistonN_mount_y_joint`` about the new y) points the cylinder along a_i = R P_i - B_i, and
the prismatic ``pistonN_elongation_joint`` slides the rod by l_i = |a_i| - rest_length, so
the rod tip sits at B_i + (rest_length + l_i) a_i / |a_i| = R P_i, on the platform.
robot_state_publisher needs a position for every one of them: ``JointPositions`` computes
them from (theta, phi) alone.

The mount frame at B_i (``piston_mounts``) has its z axis along the cylinder at the
workspace centre, so the two mount angles stay small (within +-60 deg over the workspace
of the shipped geometry) and far from the universal joint's singularity (90 deg).

Cost: this may run once per sensor sample (1 kHz) in fk_node, so the per-sample path is
plain float arithmetic, no numpy (numpy on one pose costs several times more). The
builder fills a reused JointState in place (``fill``), or writes its CDR bytes into a
reused buffer (``encode``, for ``publisher.publish(bytes)``; rclpy's conversion of the
eight joint names costs ~18 us a message, more than the rest together).

Velocities are left empty: fk_node measures positions only (the piston lengths), and a
difference of successive poses would be a noisy estimate, not a measurement.

No ROS import: ``message`` imports sensor_msgs only when called.
"""

from __future__ import annotations

import math
import struct
from array import array
from dataclasses import dataclass

from elbow_common.names import BASE_FRAME, JOINT_NAMES
from elbow_fk.kinematics import Geometry

#: prismatic: position = elongation l_i [m] (0 at the rest length, the paper's l_i)
PISTON_JOINTS = ('piston1_elongation_joint', 'piston2_elongation_joint')
#: per piston, the universal joint at B_i: (about the mount frame's x, then about the new y) [rad]
MOUNT_JOINTS = (('piston1_mount_x_joint', 'piston1_mount_y_joint'),
                ('piston2_mount_x_joint', 'piston2_mount_y_joint'))
#: the order of JointState.name and .position: the two joints of the pose first (theta, phi,
#: as elbow_angles), then l1, l2, then the mount angles of piston 1 and of piston 2
JOINT_STATE_NAMES = JOINT_NAMES + PISTON_JOINTS + MOUNT_JOINTS[0] + MOUNT_JOINTS[1]


@dataclass(frozen=True)
class PistonMount:
    """The fixed frame of piston i's universal joint: origin B_i, orientation URDF
    rpy = (roll, pitch, 0), i.e. R0 = Ry(pitch) Rx(roll), chosen so that R0's z axis is the
    cylinder's direction at the workspace centre. ``rotation`` is R0 row by row."""

    base_point: tuple[float, float, float]
    roll: float
    pitch: float
    rotation: tuple[tuple[float, float, float], ...]


def piston_mounts(geometry: Geometry) -> tuple[PistonMount, PistonMount]:
    """The mount frames of the two pistons (the URDF's ``pistonN_mount_x_joint`` origins)."""
    theta, phi = (float(v) for v in geometry.workspace_centre)
    ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
    mounts = []
    for (px, py, pz), (bx, by, bz) in zip(geometry.platform_points.tolist(),
                                         geometry.base_points.tolist()):
        ax, ay, az = _link(ct, st, cp, sp, px, py, pz, bx, by, bz)
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        dx, dy, dz = ax / norm, ay / norm, az / norm
        # Ry(pitch) Rx(roll) z = (cos(roll) sin(pitch), -sin(roll), cos(roll) cos(pitch))
        roll, pitch = math.atan2(-dy, math.hypot(dx, dz)), math.atan2(dx, dz)
        cr, sr, cq, sq = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        rotation = ((cq, sq * sr, sq * cr), (0.0, cr, -sr), (-sq, cq * sr, cq * cr))
        mounts.append(PistonMount((bx, by, bz), roll, pitch, rotation))
    return mounts[0], mounts[1]


def _link(ct, st, cp, sp, px, py, pz, bx, by, bz):
    """a = Rx(phi) Rz(theta) P - B, written out (as kinematics.inverse_kinematics_single)."""
    x, u = ct * px - st * py, st * px + ct * py
    return x - bx, cp * u - sp * pz - by, sp * u + cp * pz - bz


class JointPositions:
    """``positions(theta, phi)``: the positions of ``JOINT_STATE_NAMES`` for a pose [rad, m].
    A non-finite pose is a ValueError, never NaN positions (fk_node passes validated poses)."""

    def __init__(self, geometry: Geometry):
        self.geometry = geometry
        self.mounts = piston_mounts(geometry)
        self._rest = geometry.rest_length
        self._pistons = []
        for p, b, mount in zip(geometry.platform_points.tolist(), geometry.base_points.tolist(),
                               self.mounts):
            r = mount.rotation
            # the columns of R0: u = R0^T a expresses the link in the mount frame
            columns = tuple((r[0][k], r[1][k], r[2][k]) for k in range(3))
            self._pistons.append((*p, *b, columns))

    def __call__(self, theta: float, phi: float) -> tuple[float, ...]:
        if not (math.isfinite(theta) and math.isfinite(phi)):
            raise ValueError(f'joint positions of a non-finite pose: theta={theta!r}, phi={phi!r}')
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)
        rest = self._rest
        lengths, mounts = [], []
        for px, py, pz, bx, by, bz, columns in self._pistons:
            (c0x, c0y, c0z), (c1x, c1y, c1z), (c2x, c2y, c2z) = columns
            x, u = ct * px - st * py, st * px + ct * py
            ax, ay, az = x - bx, cp * u - sp * pz - by, sp * u + cp * pz - bz
            lengths.append(math.sqrt(ax * ax + ay * ay + az * az) - rest)
            ux = c0x * ax + c0y * ay + c0z * az
            uy = c1x * ax + c1y * ay + c1z * az
            uz = c2x * ax + c2y * ay + c2z * az
            # Rx(alpha) Ry(beta) z = (sin beta, -sin alpha cos beta, cos alpha cos beta) = u / |u|
            mounts.append(math.atan2(-uy, uz))
            mounts.append(math.atan2(ux, math.sqrt(uy * uy + uz * uz)))
        return (theta, phi, lengths[0], lengths[1], mounts[0], mounts[1], mounts[2], mounts[3])


class JointStateBuilder:
    """sensor_msgs/JointState of ``JOINT_STATE_NAMES`` for a pose, stamped with the sample's
    stamp, frame ``frame_id``; positions only (velocity and effort empty: not measured).

        builder = JointStateBuilder(geometry)
        msg = builder.message()                               # once
        builder.fill(msg, sec, nanosec, theta, phi)           # per sample, in place
        publisher.publish(msg)
        publisher.publish(builder.encode(sec, nanosec, theta, phi))   # or: the CDR bytes
    """

    def __init__(self, geometry: Geometry, frame_id: str = BASE_FRAME):
        self.positions = JointPositions(geometry)
        self.names = JOINT_STATE_NAMES
        self.frame_id = frame_id
        self._cdr = _JointStateCdr(frame_id, self.names)

    def message(self):
        """A new sensor_msgs/JointState with the names, frame and room for the positions."""
        from sensor_msgs.msg import JointState
        msg = JointState()
        msg.header.frame_id = self.frame_id
        msg.name = list(self.names)
        msg.position = [0.0] * len(self.names)
        return msg

    def fill(self, msg, sec: int, nanosec: int, theta: float, phi: float):
        """Write the stamp and the positions of (theta, phi) into ``msg`` (from ``message``):
        the position array is overwritten in place, so rclpy's setter (which checks every
        value) never runs. Returns ``msg``."""
        stamp = msg.header.stamp
        stamp.sec, stamp.nanosec = sec, nanosec
        msg.position[:] = array('d', self.positions(theta, phi))
        return msg

    def encode(self, sec: int, nanosec: int, theta: float, phi: float) -> bytes:
        """The serialized JointState (CDR, little endian) of the pose, for ``publish(bytes)``."""
        return self._cdr.encode(sec, nanosec, self.positions(theta, phi))


class _JointStateCdr:
    """A JointState with fixed names and frame in a reused buffer: only the stamp and the
    positions change. Layout (XCDR1, little endian, offsets after the 4-byte encapsulation
    header, each item aligned to its size): int32 sec, uint32 nanosec, string frame_id,
    sequence<string> name, sequence<float64> position, empty velocity and effort."""

    def __init__(self, frame_id: str, names: tuple[str, ...]):
        body = bytearray()

        def align(n):
            body.extend(b'\x00' * (-len(body) % n))

        def string(text):
            data = text.encode('utf-8') + b'\x00'
            align(4)
            body.extend(struct.pack('<I', len(data)) + data)

        body.extend(b'\x00' * 8)  # stamp, written per message
        string(frame_id)
        align(4)
        body.extend(struct.pack('<I', len(names)))
        for name in names:
            string(name)
        align(4)
        body.extend(struct.pack('<I', len(names)))
        align(8)
        self._positions_at = 4 + len(body)
        body.extend(b'\x00' * (8 * len(names)))
        body.extend(struct.pack('<II', 0, 0))  # velocity, effort: empty (already 4-aligned)
        self._buf = bytearray(b'\x00\x01\x00\x00') + body
        self._stamp = struct.Struct('<iI')
        self._values = struct.Struct(f'<{len(names)}d')

    def encode(self, sec: int, nanosec: int, values) -> bytes:
        self._stamp.pack_into(self._buf, 4, sec, nanosec)
        self._values.pack_into(self._buf, self._positions_at, *values)
        return bytes(self._buf)
