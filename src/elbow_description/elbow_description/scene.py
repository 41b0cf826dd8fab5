"""The parts of the arm drawn for one pose, in the base frame, with the pistons coloured by
their duty cycles: what elbow_visualizer turns into a visualization_msgs/MarkerArray. No ROS.

Without tf2 on the pip stack, every part is placed in the base frame from the kinematics
(R = Rx(phi) Rz(theta), a_i = R P_i - B_i), so a viewer needs no transforms at all. The
parts match the URDF's visuals (``shapes`` holds both), except that each piston is one
cylinder from B_i to R P_i, coloured by its valve's duty: grey when closed, towards red when
extending (f > 0), towards blue when retracting (f < 0), grey and see-through when no recent
duty is known. Per call ~20 us of plain float arithmetic (the node calls it at 30 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from elbow_description import shapes as look
from elbow_description.shapes import ArmShapes, Colour, Vector
from elbow_fk.kinematics import Geometry

CUBE, CYLINDER = 'cube', 'cylinder'

Quaternion = tuple[float, float, float, float]  # x, y, z, w (geometry_msgs order)

#: every part, in marker id order (id = index); the pistons last
PART_NAMES = ('upper_arm', 'base_plate', 'elbow_axis', 'pronation_shaft', 'platform', 'forearm',
              'piston1', 'piston2')
PISTON_PARTS = PART_NAMES[-2:]
_IDENTITY: Quaternion = (0.0, 0.0, 0.0, 1.0)
_ALONG_X: Quaternion = (0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5))  # z axis turned onto x


@dataclass(frozen=True)
class Part:
    """One solid: a ``CYLINDER`` (axis along its z, scale = (diameter, diameter, length), as
    visualization_msgs/Marker) or a ``CUBE`` (scale = edge lengths), placed in the base frame."""

    name: str
    id: int
    shape: str
    position: Vector
    orientation: Quaternion
    scale: Vector
    colour: Colour


def duty_colour(duty: float | None) -> Colour:
    """The colour of a piston whose valve has duty cycle ``duty`` in [-1, 1]; None: unknown."""
    if duty is None:
        return look.PISTON_CLOSED[:3] + (look.PISTON_UNKNOWN_ALPHA,)
    if not -1.0 <= duty <= 1.0:  # NaN fails too
        raise ValueError(f'a duty cycle is in [-1, 1]; got {duty!r}')
    target = look.PISTON_EXTENDING if duty > 0.0 else look.PISTON_RETRACTING
    weight = abs(duty)
    r, g, b = (c0 + weight * (c1 - c0) for c0, c1 in zip(look.PISTON_CLOSED[:3], target))
    return (r, g, b, 1.0)


def pose_quaternion(theta: float, phi: float) -> Quaternion:
    """The unit quaternion of R = Rx(phi) Rz(theta): q = q_x(phi) q_z(theta)."""
    ct, st = math.cos(theta / 2.0), math.sin(theta / 2.0)
    cp, sp = math.cos(phi / 2.0), math.sin(phi / 2.0)
    return (sp * ct, -sp * st, cp * st, cp * ct)


def axis_quaternion(x: float, y: float, z: float) -> Quaternion:
    """A unit quaternion turning the z axis onto the line of (x, y, z) (not the zero
    vector): the shortest turn onto whichever of +-(x, y, z) points up, which a cylinder
    does not tell apart, so the turn is never near 180 deg (where it is undefined)."""
    norm = math.sqrt(x * x + y * y + z * z)
    if z < 0.0:
        norm = -norm
    dx, dy, dz = x / norm, y / norm, z / norm
    # (z x d, 1 + z . d), normalised: half the angle between z and d about their normal
    w = 1.0 + dz
    scale = 1.0 / math.sqrt(2.0 * w)
    return (-dy * scale, dx * scale, 0.0, w * scale)


class ElbowScene:
    """``parts(theta, phi, duty)``: every part of ``PART_NAMES`` for a pose [rad] and the two
    valves' duty cycles ((f1, f2) in [-1, 1], or None if unknown)."""

    def __init__(self, geometry: Geometry, shapes: ArmShapes | None = None):
        self.geometry = geometry
        self.shapes = size = shapes or ArmShapes.of()
        self._platform_points = [tuple(p) for p in geometry.platform_points.tolist()]
        self._base_points = [tuple(b) for b in geometry.base_points.tolist()]
        self._platform_centre, self._platform_size = size.plate(self._platform_points)
        self._platform_z = self._platform_centre[2]
        self._forearm_mid_z, self._forearm_length = size.forearm_shell(self._platform_z)
        base_centre, base_size = size.plate(self._base_points)
        thick = 2.0 * size.forearm_radius
        self._static = (
            Part('upper_arm', 0, CYLINDER, (0.0, 0.0, size.upper_arm_length / 2.0), _IDENTITY,
                 (thick, thick, size.upper_arm_length), look.ARM),
            Part('base_plate', 1, CUBE, base_centre, _IDENTITY, base_size, look.STRUCTURE),
            Part('elbow_axis', 2, CYLINDER, (0.0, 0.0, 0.0), _ALONG_X,
                 (2.0 * size.shaft_radius, 2.0 * size.shaft_radius, size.hinge_length),
                 look.STRUCTURE),
        )

    def parts(self, theta: float, phi: float, duty: tuple[float, float] | None = None
              ) -> tuple[Part, ...]:
        colours = (duty_colour(None),) * 2 if duty is None else tuple(duty_colour(f) for f in duty)
        size = self.shapes
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(phi), math.sin(phi)

        def rotate(x, y, z):  # R v = Rx(phi) (Rz(theta) v)
            x, y = ct * x - st * y, st * x + ct * y
            return (x, cp * y - sp * z, sp * y + cp * z)

        forearm_q = pose_quaternion(theta, phi)
        half = phi / 2.0
        shaft_z = self._platform_z / 2.0
        moving = [
            Part('pronation_shaft', 3, CYLINDER, (0.0, -sp * shaft_z, cp * shaft_z),
                 (math.sin(half), 0.0, 0.0, math.cos(half)),
                 (2.0 * size.shaft_radius, 2.0 * size.shaft_radius, -self._platform_z),
                 look.STRUCTURE),
            Part('platform', 4, CUBE, rotate(*self._platform_centre), forearm_q,
                 self._platform_size, look.STRUCTURE),
            Part('forearm', 5, CYLINDER, rotate(0.0, 0.0, self._forearm_mid_z), forearm_q,
                 (2.0 * size.forearm_radius, 2.0 * size.forearm_radius, self._forearm_length),
                 look.ARM),
        ]
        diameter = 2.0 * size.cylinder_radius
        for i, ((bx, by, bz), p, colour) in enumerate(zip(self._base_points, self._platform_points,
                                                          colours)):
            tx, ty, tz = rotate(*p)
            ax, ay, az = tx - bx, ty - by, tz - bz
            length = math.sqrt(ax * ax + ay * ay + az * az)
            moving.append(Part(PISTON_PARTS[i], 6 + i, CYLINDER,
                               ((bx + tx) / 2.0, (by + ty) / 2.0, (bz + tz) / 2.0),
                               axis_quaternion(ax, ay, az), (diameter, diameter, length), colour))
        return self._static + tuple(moving)
