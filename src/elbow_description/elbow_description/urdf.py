"""The URDF of the elbow mechanism, generated from the geometry file. No ROS import.

    elbow_urdf [--geometry FILE] [--output FILE]     # prints it (or writes FILE)

The shipped one is committed as ``urdf/elbow.urdf`` and installed under
``share/elbow_description/urdf/``; a test keeps it equal to ``urdf_xml()`` of the shipped
geometry, so regenerate it after changing geometry.yaml or the plant:
``elbow_urdf --output src/elbow_description/urdf/elbow.urdf``.

The tree (a URDF cannot close the loop; each rod tip lands on the platform's P_i when the
joints take the positions of ``elbow_fk.joint_state``):

    elbow_base --elbow_flexion_joint (phi, about x)--> elbow_flexion_link
        --forearm_pronation_joint (theta, about z)--> forearm_link   (the platform: P_i)
    elbow_base --pistonN_mount_x_joint (at B_N)--> pistonN_mount_link
        --pistonN_mount_y_joint--> pistonN_cylinder_link (z along a_N)
        --pistonN_elongation_joint (l_N, prismatic)--> pistonN_rod_link (frame at the rod tip)

The root link is named ``elbow_base``, the frame every elbow message is stamped in, so
robot_state_publisher's transforms and the elbow_visualizer's markers share one fixed frame.
Plain XML, no xacro.
"""

from __future__ import annotations

import argparse
import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from elbow_common.hazards import MAX_ROD_SPEED_M_S
from elbow_common.names import BASE_FRAME, PHI_JOINT, THETA_JOINT
from elbow_description import shapes as look
from elbow_description.shapes import ArmShapes
from elbow_fk import kinematics
from elbow_fk.joint_state import MOUNT_JOINTS, PISTON_JOINTS, piston_mounts
from elbow_fk.kinematics import Geometry, GeometryError
from elbow_plant_sim.hydraulics import PlantParams

ROBOT_NAME = 'elbow'
FLEXION_LINK = 'elbow_flexion_link'
FOREARM_LINK = 'forearm_link'


def piston_links(n: int) -> tuple[str, str, str]:
    """(mount, cylinder, rod) link names of piston ``n`` (1 or 2)."""
    return f'piston{n}_mount_link', f'piston{n}_cylinder_link', f'piston{n}_rod_link'


@dataclass(frozen=True)
class JointLimit:
    lower: float     # [rad] or [m]
    upper: float
    velocity: float  # [rad/s] or [m/s]
    effort: float    # [N m] or [N]


def rod_forces(plant: PlantParams) -> tuple[float, float]:
    """(push, pull) [N]: the largest force a cylinder exerts extending and retracting, the
    filled chamber at supply pressure and the other at tank (Eq. 10 at rest)."""
    p_ext, p_tank = plant.supply_pressure_pa, plant.tank_pressure_pa
    return (p_ext * plant.area_sup - p_tank * plant.area_inf,
            p_ext * plant.area_inf - p_tank * plant.area_sup)


def joint_limits(geometry: Geometry, plant: PlantParams) -> dict[str, JointLimit]:
    """The limits the URDF declares, by joint name.

    Positions: the pose joints take the geometry's workspace (the paper's +-70 deg and
    0..90 deg), the pistons the plant's stroke end stops. Velocity and effort of a piston:
    the fastest a rod moves (``hazards.MAX_ROD_SPEED_M_S``) and its push force. Velocity and
    effort of a pose joint: what that joint alone is guaranteed at every pose of the
    workspace (1-degree grid), with the rods at their slower no-load speed and their
    smaller (pulling) force, cut to 4 significant digits: a planner that keeps to them never
    asks the pistons for more.
    """
    poses = kinematics.workspace_grid(geometry)
    jac = kinematics.jacobian(geometry, poses[:, 0], poses[:, 1])   # [:, piston, angle]
    # one joint alone at rate w needs rod speeds J[:, j] w; torque tau on it alone needs
    # rod forces J^-T[:, j] tau (virtual work, tau = J^T F)
    speed = min(plant.no_load_speeds())
    push, pull = rod_forces(plant)
    velocity = np.min(speed / np.max(np.abs(jac), axis=1), axis=0)
    force_per_torque = np.linalg.inv(np.swapaxes(jac, -1, -2))
    effort = np.min(min(push, pull) / np.max(np.abs(force_per_torque), axis=1), axis=0)
    limits = {
        THETA_JOINT: JointLimit(*geometry.theta_limits, _round_down(velocity[0]),
                                _round_down(effort[0])),
        PHI_JOINT: JointLimit(*geometry.phi_limits, _round_down(velocity[1]),
                              _round_down(effort[1])),
    }
    for i, name in enumerate(PISTON_JOINTS):
        limits[name] = JointLimit(plant.stroke_min_m[i], plant.stroke_max_m[i],
                                  MAX_ROD_SPEED_M_S, push)
    return limits


def _num(value: float) -> str:
    """The shortest text that reads back as exactly ``value``. Values computed with libm or
    LAPACK are rounded before (``_round_down``, ``MOUNT_DECIMALS``), so the text does not
    depend on the platform's last-bit rounding."""
    value = float(value)
    return repr(value + 0.0)  # + 0.0: no '-0.0'


#: the mount frames' rpy are written to this many decimals (1e-12 rad: 1e-13 m at the rod tip)
MOUNT_DECIMALS = 12


def _round_down(value: float, digits: int = 4) -> float:
    """``value`` > 0 cut (not rounded) to ``digits`` significant digits: a guaranteed figure
    stays guaranteed."""
    scale = digits - 1 - math.floor(math.log10(value))
    return math.floor(value * 10.0 ** scale) / 10.0 ** scale


def _vec(values) -> str:
    return ' '.join(_num(v) for v in values)


def _origin(parent, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)):
    ET.SubElement(parent, 'origin', xyz=_vec(xyz), rpy=_vec(rpy))


_ALONG_X = (0.0, math.pi / 2.0, 0.0)  # rpy turning a visual's z axis (a cylinder's) onto x


def _visual(link, shape: str, size: dict, material: str, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)):
    visual = ET.SubElement(link, 'visual')
    _origin(visual, xyz, rpy)
    geometry = ET.SubElement(visual, 'geometry')
    ET.SubElement(geometry, shape, {k: _num(v) if isinstance(v, float) else _vec(v)
                                    for k, v in size.items()})
    ET.SubElement(visual, 'material', name=material)


def _joint(robot, name: str, kind: str, parent: str, child: str, axis, xyz=(0.0, 0.0, 0.0),
           rpy=(0.0, 0.0, 0.0), limit: JointLimit | None = None, comment: str = ''):
    if comment:
        robot.append(ET.Comment(f' {comment} '))
    joint = ET.SubElement(robot, 'joint', name=name, type=kind)
    _origin(joint, xyz, rpy)
    ET.SubElement(joint, 'parent', link=parent)
    ET.SubElement(joint, 'child', link=child)
    ET.SubElement(joint, 'axis', xyz=_vec(axis))
    if limit is not None:
        ET.SubElement(joint, 'limit', lower=_num(limit.lower), upper=_num(limit.upper),
                      effort=_num(limit.effort), velocity=_num(limit.velocity))


def urdf_xml(geometry: Geometry | None = None, plant: PlantParams | None = None) -> str:
    """The URDF text of the mechanism of ``geometry`` (default: the shipped geometry.yaml)
    driven by ``plant`` (default: the shipped plant, for the stroke limits and sizes)."""
    geometry = geometry or Geometry.from_yaml()
    plant = plant or PlantParams.defaults()
    size = ArmShapes.of(plant)
    limits = joint_limits(geometry, plant)
    base_centre, base_plate = size.plate(geometry.base_points)
    platform_centre, platform_plate = size.plate(geometry.platform_points)
    try:
        forearm_mid_z, forearm_length = size.forearm_shell(platform_centre[2])
    except ValueError as exc:
        raise GeometryError(f'{geometry.source}: {exc}') from None

    robot = ET.Element('robot', name=ROBOT_NAME)
    robot.append(ET.Comment(
        f' Generated by elbow_urdf (elbow_description.urdf) from {Path(geometry.source).name} '
        f'and the plant parameters (strokes, bore, rod, forearm): do not edit, regenerate. '
        f'Frames: REP 103, metres, radians; {BASE_FRAME} is the frame of every elbow topic. '))
    for name, rgba in (('arm', look.ARM), ('structure', look.STRUCTURE), ('rod', look.ROD),
                       ('piston', look.PISTON_CLOSED)):
        material = ET.SubElement(robot, 'material', name=name)
        ET.SubElement(material, 'color', rgba=_vec(rgba))

    # -- the pose chain: base -> flexion (phi) -> pronation (theta) -> forearm platform
    base = ET.SubElement(robot, 'link', name=BASE_FRAME)
    _visual(base, 'cylinder', {'radius': size.forearm_radius, 'length': size.upper_arm_length},
            'arm', xyz=(0.0, 0.0, size.upper_arm_length / 2.0))
    _visual(base, 'box', {'size': base_plate}, 'structure', xyz=base_centre)
    _visual(base, 'cylinder', {'radius': size.shaft_radius, 'length': size.hinge_length},
            'structure', rpy=_ALONG_X)
    flexion = ET.SubElement(robot, 'link', name=FLEXION_LINK)
    _visual(flexion, 'cylinder', {'radius': size.shaft_radius, 'length': -platform_centre[2]},
            'structure', xyz=(0.0, 0.0, platform_centre[2] / 2.0))
    forearm = ET.SubElement(robot, 'link', name=FOREARM_LINK)
    _visual(forearm, 'box', {'size': platform_plate}, 'structure', xyz=platform_centre)
    _visual(forearm, 'cylinder', {'radius': size.forearm_radius, 'length': forearm_length}, 'arm',
            xyz=(0.0, 0.0, forearm_mid_z))
    _joint(robot, PHI_JOINT, 'revolute', BASE_FRAME, FLEXION_LINK, (1.0, 0.0, 0.0),
           limit=limits[PHI_JOINT],
           comment='flexion phi (paper Eq. 1: R = Rx(phi) Rz(theta)); velocity and effort: what '
                   'the joint alone is guaranteed over the workspace '
                   '(elbow_description.urdf.joint_limits)')
    _joint(robot, THETA_JOINT, 'revolute', FLEXION_LINK, FOREARM_LINK, (0.0, 0.0, 1.0),
           limit=limits[THETA_JOINT], comment='pronation/supination theta, about the forearm axis')

    # -- the pistons: universal joint at B_i, cylinder along a_i, rod sliding by l_i
    for n, (mount, piston, (x_joint, y_joint)) in enumerate(
            zip(piston_mounts(geometry), PISTON_JOINTS, MOUNT_JOINTS), start=1):
        mount_link, cylinder_link, rod_link = piston_links(n)
        limit = limits[piston]
        # body and rod drawn equally long, together the pin-to-pin length at full stroke:
        # they never come apart (the rod may show behind the body near full retraction)
        drawn = (geometry.rest_length + limit.upper) / 2.0
        ET.SubElement(robot, 'link', name=mount_link)
        cylinder = ET.SubElement(robot, 'link', name=cylinder_link)
        _visual(cylinder, 'cylinder', {'radius': size.cylinder_radius, 'length': drawn}, 'piston',
                xyz=(0.0, 0.0, drawn / 2.0))
        rod = ET.SubElement(robot, 'link', name=rod_link)
        _visual(rod, 'cylinder', {'radius': size.rod_radius, 'length': drawn}, 'rod',
                xyz=(0.0, 0.0, -drawn / 2.0))
        _joint(robot, x_joint, 'continuous', BASE_FRAME, mount_link, (1.0, 0.0, 0.0),
               xyz=mount.base_point,
               rpy=(round(mount.roll, MOUNT_DECIMALS), round(mount.pitch, MOUNT_DECIMALS), 0.0),
               comment=f'piston {n}: universal joint at B{n} (passive); its frame\'s z axis is the '
                       f'cylinder at the workspace centre')
        _joint(robot, y_joint, 'continuous', mount_link, cylinder_link, (0.0, 1.0, 0.0))
        _joint(robot, piston, 'prismatic', cylinder_link, rod_link, (0.0, 0.0, 1.0),
               xyz=(0.0, 0.0, geometry.rest_length), limit=limit,
               comment=f'piston {n}: elongation l{n}, 0 at the rest length; limits: the plant\'s '
                       f'stroke end stops')
    ET.indent(robot, '  ')
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding='unicode') + '\n'


def installed_urdf() -> Path:
    """share/elbow_description/urdf/elbow.urdf of the installed package."""
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory('elbow_description')) / 'urdf' / 'elbow.urdf'


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='elbow_urdf', description='Print the URDF of the elbow '
                                 'mechanism, generated from a geometry file.')
    ap.add_argument('--geometry', default='', metavar='FILE',
                    help='mechanism geometry YAML (default: the shipped elbow_fk geometry.yaml)')
    ap.add_argument('--output', '-o', default='', metavar='FILE',
                    help='write FILE instead of printing')
    args = ap.parse_args(argv)
    try:
        text = urdf_xml(Geometry.from_yaml(args.geometry or None))
    except GeometryError as exc:
        print(f'elbow_urdf: error: {exc}', file=sys.stderr)
        return 2
    if args.output:
        try:
            Path(args.output).write_text(text)
        except OSError as exc:
            print(f'elbow_urdf: error: {args.output}: {exc.strerror}', file=sys.stderr)
            return 2
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
